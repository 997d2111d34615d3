# The flight runtime against the SITL simulator (`quad sitl` writes its own copy of this with
# free ports and an output folder). Relative paths are taken from this file's folder.
body: drone1
zenoh:
  mode: peer
  connect: ["tcp/127.0.0.1:7447"]     # the simulator listens here
  listen: []
  key_prefix: ""
policy: ../../policy/models/position.onnx   # or: pid (the PID baseline, no file)
vehicle: ../../sim/vehicles/thesis.yaml
driver: "sim://drone1"                # sitl/drone1/motors over the session above
control_period_s: null                # the policy's own (0.02 s for the thesis policies)
geofence: {x_m: [-3, 3], y_m: [-3, 3], altitude_m: [0, 3]}
pose_timeout_s: 0.04
failsafe_timeout_s: 0.5
failsafe: {action: land}             # a flown landing; or {action: descend, …}, {action: cut}
attitude_limit_rad: 1.2
log_dir: ../../logs/sitl
mavlink: null
lockstep: true                        # tick on the simulator's frames: deterministic
status_rate_hz: 10
mocap: {clock: shared}                # the simulator stamps poses with the runtime's clock: delays are seen
estimator: {prediction: vehicle}      # between poses and over the delay: the vehicle model, the commands sent
