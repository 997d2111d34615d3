"""Every shell command shown in README.md and docs/*.md still works as written.

Commands are taken from fenced code blocks (```sh, ```bash, ```console, ```shell or an
unlabelled fence) whose lines start with `quad`, `export-policy`, `flight-runtime`,
`sitl-bench`, `python -m …`, `python bench/…` or `make` (after an optional `sudo -u USER`
and a path to a `bin/` folder). Each is checked without running it:

- `quad …`: the real parser of `tools.cli` parses the exact arguments, so a renamed or
  missing option, a bad choice or a wrong type fails with the file and line;
- `export-policy`, `sitl-bench`, `flight-runtime`, `python -m firmware_py`: their own parsers;
- `python -m MODULE`: the module can be found; `python bench/X.py`: the script exists and
  names every option shown;
- `make TARGET`: the Makefile has the target, and its `quad` recipe lines are checked too;
- every argument naming a file in the repository exists, unless an earlier command of the
  same page writes it (`--out`, `--json`, `--plots`, …); absolute paths (a Raspberry Pi's
  /etc, /opt) and data beside the checkout (`../shared/data`) are not required.

A few cheap commands then run for real, their outputs redirected into a temporary folder.
Hardware commands (`quad motors`, `flight-runtime` on a Pi, `systemctl`) are only parsed.
"""

from __future__ import annotations

import argparse
import contextlib
import glob
import importlib.util
import io
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SHELL_FENCES = {"", "sh", "bash", "console", "shell", "shell-session"}
PROGRAMS = {"quad", "export-policy", "flight-runtime", "sitl-bench", "python", "python3", "make"}
OUTPUT_OPTIONS = {"--out", "--json", "--plots", "--plot", "--logs"}
PATH_SUFFIXES = (".onnx", ".yaml", ".yml", ".csv", ".pt", ".json", ".png", ".ulg", ".py", ".md")
OPTIONAL_ROOTS = ("../shared/",)
DEMO_COMMAND = "quad sitl --scenario square_z --lockstep --out demo/sitl"


@dataclass(frozen=True)
class Command:
    where: str            # "README.md:42"
    argv: tuple[str, ...]  # the program's name first, without sudo or a bin/ path

    @property
    def text(self) -> str:
        return " ".join(self.argv)


def doc_files() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _shell_lines(text: str):
    """(line number, logical line) of every shell fence, continuations joined."""
    fence, pending, start = None, "", 0
    for number, raw in enumerate(text.splitlines(), start=1):
        stripped = raw.strip()
        if stripped.startswith("```"):
            if fence is None:
                fence = stripped[3:].strip().split()[0].lower() if stripped[3:].strip() else ""
            else:
                fence = None
            pending = ""
            continue
        if fence is None or fence not in SHELL_FENCES:
            continue
        if stripped.startswith("$ "):
            stripped = stripped[2:]
        if not pending:
            start = number
        if stripped.endswith("\\"):
            pending += stripped[:-1] + " "
            continue
        yield start, pending + stripped
        pending = ""


def _program(tokens: list[str]) -> list[str]:
    """The tokens from the program on: `sudo [-u USER]` and a `…/bin/` prefix removed."""
    if tokens[:1] == ["sudo"]:
        tokens = tokens[3:] if tokens[1:2] == ["-u"] else tokens[1:]
    if tokens and ("/bin/" in tokens[0] or tokens[0].startswith("bin/")):
        tokens = [tokens[0].rsplit("/", 1)[1], *tokens[1:]]
    return tokens


def extract_commands(text: str, source: str) -> list[Command]:
    """The commands of PROGRAMS in `text`'s shell fences; `source` names the file in messages."""
    commands = []
    for number, line in _shell_lines(text):
        try:
            lexer = shlex.shlex(line, posix=True, punctuation_chars=True)
            lexer.whitespace_split = True
            lexer.commenters = "#"
            tokens = list(lexer)
        except ValueError as exc:
            commands.append(Command(f"{source}:{number}", ("<unparsable>", line, str(exc))))
            continue
        segment: list[str] = []
        for token in [*tokens, ";"]:
            if token in {"&&", "||", ";", "|", "&"}:
                argv = _program(segment) if segment else []
                if argv and argv[0] in PROGRAMS and not _is_plain_python(argv):
                    commands.append(Command(f"{source}:{number}", tuple(argv)))
                segment = []
            else:
                segment.append(token)
    return commands


def _is_plain_python(argv: list[str]) -> bool:
    """`python -c …` or a python line that is neither `-m` nor a bench/ script: not ours to check."""
    if argv[0] not in {"python", "python3"}:
        return False
    return not (argv[1:2] == ["-m"] or (len(argv) > 1 and argv[1].startswith("bench/")))


def _parse(parser_factory, args: list[str]) -> str | None:
    """None if the arguments parse (or ask for --help), else argparse's message."""
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            parser_factory().parse_args(args)
    except SystemExit as exc:
        if exc.code not in (0, None):
            return err.getvalue().strip().splitlines()[-1] if err.getvalue().strip() else f"exit {exc.code}"
    return None


def _standalone_parser(command: str, prog: str):
    from tools import cli

    def factory():
        parser = argparse.ArgumentParser(prog=prog)
        cli.command_module(command).add_arguments(parser)
        return parser
    return factory


def _looks_like_path(token: str) -> bool:
    if token.startswith("-") or ":" in token or "=" in token or token in {".", ".."}:
        return False
    return "/" in token or token.lower().endswith(PATH_SUFFIXES)


def _path_errors(args: list[str], produced: set[str]) -> list[str]:
    """Paths among `args` that should exist and do not; outputs are added to `produced`."""
    errors = []
    for i, token in enumerate(args):
        if i > 0 and args[i - 1] in OUTPUT_OPTIONS:
            produced.add(token.rstrip("/"))
            continue
        if not _looks_like_path(token) or token.startswith(("/", "~")):
            continue
        if token.startswith(OPTIONAL_ROOTS):
            continue
        if any(token == p or token.startswith(p + "/") for p in produced):
            continue
        if any(ch in token for ch in "*?["):
            if glob.glob(str(ROOT / token)):
                continue
        elif (ROOT / token).exists():
            continue
        errors.append(f"no such file in the repository: {token}")
    return errors


def _make_recipe(target: str) -> list[list[str]] | None:
    """The `quad` lines of a Makefile target's recipe as argv lists, or None without the target."""
    lines = (ROOT / "Makefile").read_text().splitlines()
    for i, line in enumerate(lines):
        if re.match(rf"^{re.escape(target)}\s*:", line):
            recipe = []
            for body in lines[i + 1:]:
                if not body.startswith("\t"):
                    break
                tokens = shlex.split(body.strip().replace("$(BIN)/", ""))
                if tokens and tokens[0] == "quad":
                    recipe.append(tokens)
            return recipe
    return None


def check_command(command: Command, produced: set[str]) -> list[str]:
    """What is wrong with `command` as written (empty: nothing), each message naming where it is."""
    argv = list(command.argv)
    program, args = argv[0], argv[1:]
    errors: list[str] = []
    if program == "<unparsable>":
        return [f"{command.where}: cannot split {args[0]!r}: {args[1]}"]
    if program == "quad":
        from tools import cli
        message = _parse(lambda: cli.build_parser(args), args)
        errors += [message] if message else []
    elif program in {"export-policy", "sitl-bench"}:
        name = {"export-policy": "export-policy", "sitl-bench": "sitl"}[program]
        message = _parse(_standalone_parser(name, program), args)
        errors += [message] if message else []
    elif program == "flight-runtime" or (program.startswith("python") and args[:2] == ["-m", "firmware_py"]):
        from firmware_py.__main__ import build_parser
        rest = args if program == "flight-runtime" else args[2:]
        message = _parse(build_parser, rest)
        errors += [message] if message else []
        args = rest
    elif program.startswith("python") and args[:1] == ["-m"]:
        module = args[1] if len(args) > 1 else ""
        if not module or importlib.util.find_spec(module) is None:
            errors.append(f"no module {module!r}")
        args = args[2:]
    elif program.startswith("python"):
        script = ROOT / args[0]
        if not script.is_file():
            errors.append(f"no such script: {args[0]}")
        else:
            known = script.read_text() + (ROOT / "bench" / "_common.py").read_text()
            errors += [f"{args[0]} has no option {opt}" for opt in args[1:]
                       if opt.startswith("--") and f'"{opt.split("=")[0]}"' not in known]
        args = args[1:]
    elif program == "make":
        for target in args or ["all"]:
            recipe = _make_recipe(target)
            if recipe is None:
                errors.append(f"the Makefile has no target {target!r}")
                continue
            for tokens in recipe:
                errors += check_command(Command(f"{command.where} (make {target})", tuple(tokens)), produced)
        return errors
    errors += _path_errors(args, produced)
    return [f"{command.where}: `{command.text}`: {e}" for e in errors]


def all_commands() -> list[Command]:
    return [c for path in doc_files()
            for c in extract_commands(path.read_text(), path.relative_to(ROOT).as_posix())]


def _checked_pages() -> dict[str, list[str]]:
    """Per page, the errors of its commands in order (outputs of earlier commands count)."""
    results: dict[str, list[str]] = {}
    for path in doc_files():
        source = path.relative_to(ROOT).as_posix()
        produced: set[str] = set()
        for command in extract_commands(path.read_text(), source):
            results.setdefault(command.where, []).extend(check_command(command, produced))
    return results


# --- the documents ---------------------------------------------------------------------------

def test_the_docs_show_enough_commands_to_be_worth_checking():
    commands = all_commands()
    programs = {c.argv[0] for c in commands}
    assert len(commands) >= 40, [c.text for c in commands]
    assert {"quad", "make", "flight-runtime"} <= programs


def test_every_command_in_the_docs_parses_and_names_existing_files():
    errors = [e for page in _checked_pages().values() for e in page]
    assert not errors, "\n".join(errors)


def test_the_readme_shows_the_two_set_up_commands_and_the_demo_is_the_makefiles():
    readme = (ROOT / "README.md").read_text()
    lines = {c.text for c in extract_commands(readme, "README.md")}
    assert {"make demo", "make test", DEMO_COMMAND} <= lines
    assert _make_recipe("demo") == [DEMO_COMMAND.split()]


def test_no_doc_links_outside_the_repository_or_narrates_history():
    problems = []
    for path in doc_files():
        for number, line in enumerate(path.read_text().splitlines(), start=1):
            where = f"{path.relative_to(ROOT)}:{number}"
            if re.search(r"SPEC\.md|shared/seed|\.\./shared/(?!data/)", line):
                problems.append(f"{where}: points outside the repository: {line.strip()}")
            if re.search(r"\bsessions? [0-9]|\bissue [0-9]+|\bwork period\b|\bwe found in\b", line, re.I):
                problems.append(f"{where}: narrates history: {line.strip()}")
    assert not problems, "\n".join(problems)


PACKAGE_PATH = re.compile(r"(?<![\w./<-])((?:sim|wire|estimation|policy|training|firmware_py|drivers|sitl|"
                          r"sysid|discrepancy|tools|bench|tests|schema|systemd)/[\w/.-]*"
                          r"\.(?:py|yaml|onnx|json|md|service))")


def test_every_repository_file_the_docs_name_exists():
    problems = [f"{path.relative_to(ROOT)}:{number}: no such file: {name}"
                for path in doc_files()
                for number, line in enumerate(path.read_text().splitlines(), start=1)
                for name in PACKAGE_PATH.findall(line) if not (ROOT / name).exists()]
    assert not problems, "\n".join(problems)


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_every_relative_link_in_the_docs_resolves():
    problems = []
    for path in doc_files():
        text = path.read_text()
        for number, line in enumerate(text.splitlines(), start=1):
            for target in re.findall(r"\]\(([^)\s]+)\)", line):
                if re.match(r"[a-z]+://|mailto:", target):
                    continue
                file_part, _, anchor = target.partition("#")
                linked = (path.parent / file_part).resolve() if file_part else path
                where = f"{path.relative_to(ROOT)}:{number}"
                if not linked.exists():
                    problems.append(f"{where}: broken link {target}")
                elif anchor and linked.suffix == ".md":
                    headings = re.findall(r"^#+ (.+)$", linked.read_text(), re.M)
                    if anchor not in {_slug(h) for h in headings}:
                        problems.append(f"{where}: no heading #{anchor} in {file_part or path.name}")
    assert not problems, "\n".join(problems)


# --- the checker itself, on a page with mistakes -----------------------------------------------

SYNTHETIC = """\
Some text with `quad simulate --bogus` inline: not a fenced command.

```yaml
quad: not a command in a yaml block
```

```sh
quad simulate --vehicle sim/vehicles/thesis.yaml --trajectory z --out f.csv --no-such-option 3
quad simulate --vehicle sim/vehicles/thesis.yaml --trajectory z \\
    --out g.csv   # a continuation and a comment
quad replay g.csv --vehicle sim/vehicles/missing.yaml --out r.csv
quad evaluate hover --policy policy/models/hover.onnx --episodes 100
make no-such-target
sudo -u quadrl /opt/quadrl/.venv/bin/flight-runtime --config /etc/quadrl/runtime.yaml
uname -m
```
"""


def test_the_extractor_takes_shell_fences_only_and_joins_continuations():
    commands = extract_commands(SYNTHETIC, "page.md")
    assert [c.where for c in commands] == [f"page.md:{n}" for n in (8, 9, 11, 12, 13, 14)]
    assert commands[1].argv[-2:] == ("--out", "g.csv")
    assert commands[-1].argv == ("flight-runtime", "--config", "/etc/quadrl/runtime.yaml")


def test_the_checker_fails_on_a_missing_option_a_missing_file_and_a_missing_make_target():
    produced: set[str] = set()
    results = [check_command(c, produced) for c in extract_commands(SYNTHETIC, "page.md")]
    bad_option, continued, missing_vehicle, no_json, no_target, on_the_pi = results
    assert len(bad_option) == 1 and bad_option[0].startswith("page.md:8: ")
    assert "--no-such-option" in bad_option[0]
    assert continued == []
    assert missing_vehicle == ["page.md:11: `quad replay g.csv --vehicle sim/vehicles/missing.yaml "
                               "--out r.csv`: no such file in the repository: sim/vehicles/missing.yaml"]
    assert len(no_json) == 1 and "--json" in no_json[0]       # evaluate's report is required
    assert no_target and "no-such-target" in no_target[0]
    assert on_the_pi == []                                       # parsed only; /etc is the Pi's


# --- a few for real ----------------------------------------------------------------------------

def _doc_command(*prefix: str) -> Command:
    matches = [c for c in all_commands() if c.argv[:len(prefix)] == prefix]
    assert matches, f"no command starting {' '.join(prefix)!r} in the docs any more"
    return matches[0]


def _into(argv: tuple[str, ...], tmp_path: Path, **replace: str) -> list[str]:
    """`argv` with every output option's value moved into tmp_path and `--OPT VALUE` replaced."""
    out = list(argv)
    for i in range(1, len(out)):
        option = out[i - 1]
        if option in OUTPUT_OPTIONS:
            out[i] = str(tmp_path / Path(out[i]).name)
        elif option.startswith("--") and option[2:].replace("-", "_") in replace:
            out[i] = replace[option[2:].replace("-", "_")]
    return out


def _run(argv: list[str], timeout: float = 300) -> subprocess.CompletedProcess:
    program, args = argv[0], argv[1:]
    module = {"quad": ["tools.cli"], "flight-runtime": ["firmware_py"]}[program]
    result = subprocess.run([sys.executable, "-m", *module, *args], cwd=ROOT, capture_output=True,
                            text=True, timeout=timeout)
    assert result.returncode == 0, f"{' '.join(argv)}\n{result.stdout[-2000:]}\n{result.stderr[-2000:]}"
    return result


def test_quad_help_runs():
    command = _doc_command("quad", "--help")
    assert "simulate" in _run(list(command.argv)).stdout


def test_flight_runtime_help_runs():
    command = _doc_command("flight-runtime", "--help")
    assert "--config" in _run(list(command.argv)).stdout


def test_the_documented_simulate_command_flies(tmp_path):
    command = _doc_command("quad", "simulate")
    argv = _into(command.argv, tmp_path, trajectory="liftoff")
    assert "flight completed" in _run(argv).stdout


def test_the_documented_hover_evaluation_runs_on_two_episodes(tmp_path):
    command = _doc_command("quad", "evaluate", "hover", "--policy", "policy/models/hover.onnx")
    argv = _into(command.argv, tmp_path, episodes="2")
    if "--episodes" not in argv:
        argv += ["--episodes", "2"]
    _run(argv)
    assert list(tmp_path.glob("*.json"))


def test_the_documented_inertia_command_runs(tmp_path):
    command = _doc_command("quad", "sysid", "inertia")
    assert "Izz" in _run(_into(command.argv, tmp_path)).stdout or list(tmp_path.iterdir())


def test_the_documented_testbench_commands_run_one_after_the_other(tmp_path):
    make = _doc_command("quad", "sysid", "make-testbench")
    fit = _doc_command("quad", "sysid", "testbench")
    _run(_into(make.argv, tmp_path))
    written = Path(make.argv[make.argv.index("--out") + 1]).name
    argv = [str(tmp_path / written) if a == make.argv[make.argv.index("--out") + 1] else a
            for a in _into(fit.argv, tmp_path)]
    assert "ct" in _run(argv).stdout
