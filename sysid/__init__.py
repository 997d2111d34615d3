"""System identification (thesis chapter 5; SPEC §12): the model's parameters from measurements.

Step 1, what can be measured: `sysid.testbench` fits the thrust and torque coefficients
and the PWM→Ω map to a motor testbench run, `sysid.synthetic` makes such runs with a known
truth, `sysid.inertia` adds up a component model of the inertia. Pure functions on numpy
arrays and plain data; the `quad sysid` command (`tools/sysid_cmd.py`) reads and writes
the files, `sysid.plots` draws the figures (matplotlib, imported only there).
"""
