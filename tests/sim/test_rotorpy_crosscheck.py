"""Cross-check of the nominal dynamics (SPEC §4) against the independent simulator RotorPy.

RotorPy 3.0.0 (`rotorpy.vehicles.multirotor.Multirotor`) flies the same vehicle with
aerodynamics off (`aero=False`: no parasitic drag, rotor drag, translational lift or
flapping), no wind, no ground, no motor noise, and the same rotor speeds held for each
0.02 s tick. Its motor model dΩ/dt = (Ω_cmd − Ω)/τ_m is made exactly lag-free: τ_m is
1e-4 s and, before every tick, its rotor-speed state is set to the command, so dΩ/dt = 0
throughout (a tiny τ alone would make its ODE stiff). It integrates each tick with scipy
`solve_ivp`, here DOP853 at rtol = atol = 1e-12, so it is the reference solution.

Frames. RotorPy's world is ENU-like (z up, weight −m g e_z) and its body is FLU (thrust
along +z_body); its attitude is a scalar-last quaternion. With W: NED → ENU,
(x_e, y_e, z_e) = (y_n, x_n, −z_n), and B = diag(1, −1, −1): FRD ↔ FLU,
    position x_rp = W p,  velocity v_rp = W R v_b (RotorPy's v is in the world),
    attitude  R_rp = W R B,   rates w_rp = B ω.
Rotors. RotorPy's own layout (its hummingbird_params) numbers r1 front-left, r2
front-right, r3 rear-right, r4 rear-left, so RotorPy rotor j is our motor
(3, 1, 4, 2)[j]; positions are B r_i. Its yaw torque is +rotor_dir k_m Ω² about +z_FLU
(up), our reaction torque is spin_i cτ Ω² about +z_FRD (down), hence rotor_dir = −spin.
RotorPy hard-codes g = 9.81, as our vehicles do (asserted).

Tolerance reached over the 2 s manoeuvre (roll swings 45°–50°, pitch 12°–14°, yaw
48°–53°; the vehicle travels 3–8 m on each axis), worst tick of 100, thesis vehicle and a
variant with reversed spin, Ixx ≠ Iyy and another mass:
    default step (RK4, dt 0.02 s, 1 sub-step): position 8e-8 m, velocity 6e-8 m/s,
        attitude 2e-9 rad, rates 1.3e-10 rad/s   -> asserted 1e-6, 1e-6, 1e-8, 1e-9;
    10 sub-steps: position 8e-12 m, velocity 6e-12 m/s, attitude 2e-13 rad,
        rates 1.4e-14 rad/s                      -> asserted 1e-10, 1e-10, 1e-11, 1e-12.
The difference shrinks 10⁴-fold for 10× finer steps (dt⁴): it is our RK4 truncation
error alone, i.e. both simulators integrate the same equations of motion.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rotorpy")
from rotorpy.vehicles.multirotor import Multirotor
from scipy.spatial.transform import Rotation

from sim import rotations
from sim.dynamics import Model, step
from sim.state import initial_state
from sim.vehicle import bundled_vehicle, load_vehicle, parse_vehicle

DT = 0.02
TICKS = 100  # 2 s
W = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # NED -> ENU
B = np.diag([1.0, -1.0, -1.0])  # FRD <-> FLU
# RotorPy rotor j (front-left, front-right, rear-right, rear-left) is our motor OURS_OF_RP[j] + 1.
OURS_OF_RP = np.array([2, 0, 3, 1])
ROLL_MIX = np.array([-1.0, 1.0, 1.0, -1.0])  # sign of each motor's thrust in tau_x (SPEC §4)
PITCH_MIX = np.array([1.0, -1.0, 1.0, -1.0])


def thesis():
    return load_vehicle(bundled_vehicle("thesis"))


def variant():
    """Reversed spin, unequal Ixx/Iyy (gyroscopic coupling) and another mass."""
    data = thesis().to_mapping() | {"name": "variant", "mass_kg": 2.1, "spin": [-1, -1, 1, 1],
                                    "inertia_kgm2": [0.045, 0.065, 0.1]}
    return parse_vehicle(data)


def rotorpy_params(vehicle) -> dict:
    l, act = vehicle.arm_m, vehicle.actuator
    pos_frd = l * np.array([[1, 1, 0], [-1, -1, 0], [1, -1, 0], [-1, 1, 0]], dtype=float)
    ixx, iyy, izz = vehicle.inertia_kgm2
    return {
        "mass": vehicle.mass_kg, "Ixx": ixx, "Iyy": iyy, "Izz": izz,
        "Ixy": 0.0, "Ixz": 0.0, "Iyz": 0.0, "num_rotors": 4,
        "rotor_pos": {f"r{j + 1}": B @ pos_frd[i] for j, i in enumerate(OURS_OF_RP)},
        "rotor_directions": -np.array(vehicle.spin)[OURS_OF_RP],
        "k_eta": act.thrust_coeff, "k_m": act.torque_coeff,
        "tau_m": 1e-4, "motor_noise_std": 0.0,
        "rotor_speed_min": act.min, "rotor_speed_max": act.max,
    }


def to_rotorpy(state: np.ndarray) -> dict:
    """One of our 13-value states as RotorPy's state dict (ENU/FLU, scalar-last quaternion)."""
    rot = rotations.rotation_matrix(state[6:10])
    return {"x": W @ state[0:3], "v": W @ rot @ state[3:6],
            "q": Rotation.from_matrix(W @ rot @ B).as_quat(), "w": B @ state[10:13],
            "wind": np.zeros(3), "rotor_speeds": np.zeros(4)}


def manoeuvre(vehicle) -> np.ndarray:
    """(TICKS, 4) rotor speeds: hover ± sinusoidal thrust, roll, pitch and yaw differentials."""
    t = np.arange(TICKS)[:, None] * DT
    return vehicle.hover_command() * (
        1.0 + 0.02 * np.sin(2 * np.pi * 0.5 * t)
        + 0.01 * np.sin(2 * np.pi * 1.0 * t) * ROLL_MIX
        + 0.01 * np.sin(2 * np.pi * 0.7 * t + 1.0) * PITCH_MIX
        + 0.04 * np.cos(2 * np.pi * 0.4 * t) * np.array(vehicle.spin))


def fly_both(vehicle, substeps: int):
    """Worst per-tick difference (position, velocity, attitude angle, rates) and our trajectory."""
    rp = Multirotor(rotorpy_params(vehicle), control_abstraction="cmd_motor_speeds",
                    aero=False, enable_ground=False,
                    integrator_kwargs={"method": "DOP853", "rtol": 1e-12, "atol": 1e-12})
    ours = initial_state(1, position=(0.0, 0.0, -10.0), euler=(0.2, -0.1, 0.5),
                         velocity=(0.5, -0.3, 0.2), rates=(0.3, -0.2, 0.4))
    theirs = to_rotorpy(ours[0])
    model, cmds = Model.from_vehicle(vehicle), manoeuvre(vehicle)
    assert np.all((cmds > vehicle.actuator.min) & (cmds < vehicle.actuator.max))
    worst, track = np.zeros(4), []
    for cmd in cmds:
        theirs["rotor_speeds"] = cmd[OURS_OF_RP].copy()  # no motor lag: dΩ/dt = 0 over the tick
        theirs = rp.step(theirs, {"cmd_motor_speeds": cmd[OURS_OF_RP]}, DT)
        ours = step(model, ours, cmd[None, :], DT, substeps=substeps)
        mine = to_rotorpy(ours[0])
        angle = (Rotation.from_quat(mine["q"]).inv() * Rotation.from_quat(theirs["q"])).magnitude()
        diff = [np.abs(mine[k] - theirs[k]).max() for k in ("x", "v", "w")]
        worst = np.maximum(worst, [diff[0], diff[1], angle, diff[2]])
        track.append(ours[0].copy())
    return worst, np.array(track)


def test_the_frame_conversion_points_nose_right_wing_and_belly_where_rotorpy_expects():
    level_north = initial_state(1)[0]
    r_enu = Rotation.from_quat(to_rotorpy(level_north)["q"]).as_matrix()
    np.testing.assert_allclose(r_enu @ [1, 0, 0], [0, 1, 0], atol=1e-15)  # nose: north = ENU +y
    np.testing.assert_allclose(r_enu @ [0, -1, 0], [1, 0, 0], atol=1e-15)  # right wing: east
    np.testing.assert_allclose(r_enu @ [0, 0, -1], [0, 0, -1], atol=1e-15)  # belly (FLU −z): down
    # Yawed 30° to the right (towards east) in NED is a heading of 90° − 30° = 60° in ENU,
    # and a nose-up pitch stays nose-up, a right-wing-down roll stays right-wing-down.
    tilted = initial_state(1, euler=(0.1, 0.2, np.radians(30)))[0]
    r_enu = Rotation.from_quat(to_rotorpy(tilted)["q"]).as_matrix()
    r_ned = rotations.rotation_matrix(tilted[6:10])
    np.testing.assert_allclose(r_enu @ B, W @ r_ned, atol=1e-15)
    nose, right = r_enu @ [1, 0, 0], r_enu @ [0, -1, 0]
    assert np.degrees(np.arctan2(nose[1], nose[0])) == pytest.approx(60.0, abs=1e-9)
    assert nose[2] > 0.15 and right[2] < -0.05


@pytest.mark.parametrize("make_vehicle", [thesis, variant], ids=["thesis", "reversed-spin-variant"])
@pytest.mark.parametrize("substeps, tol", [(1, (1e-6, 1e-6, 1e-8, 1e-9)),
                                           (10, (1e-10, 1e-10, 1e-11, 1e-12))])
def test_rotorpy_and_quadrl_fly_the_same_2s_manoeuvre(make_vehicle, substeps, tol):
    vehicle = make_vehicle()
    assert vehicle.gravity_mps2 == 9.81  # RotorPy's g is fixed
    worst, track = fly_both(vehicle, substeps)
    euler = np.degrees(rotations.to_euler(track[:, 6:10]))
    assert np.all(np.ptp(euler, axis=0) > 10.0), "the manoeuvre must move all three axes"
    assert np.ptp(track[:, 0:3], axis=0).max() > 1.0
    labels = ("position [m]", "velocity [m/s]", "attitude [rad]", "rates [rad/s]")
    for label, err, bound in zip(labels, worst, tol):
        assert err < bound, f"{label}: quadrl and RotorPy differ by {err:.3g} > {bound:g}"
