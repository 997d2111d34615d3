# The real drone: a Raspberry Pi 3B+ with ESCs on four GPIOs through pigpiod, the arena's
# motion capture through `quad mocap-bridge` on the ground station, MAVLink to the ground station.
# Installed as /etc/quadrl/runtime.yaml (docs/install-raspberry-pi.md); absolute paths there.
body: drone1
# Secure by default (docs/security.md): mutual TLS with the files of `quad keys init`, signed
# MAVLink with the file of `quad keys mavlink`; without them a hardware driver is refused.
zenoh:
  mode: peer
  connect: ["tls/192.168.1.10:7447"]  # the ground station running the mocap bridge
  listen: []
  key_prefix: ""
  tls: {root_ca_certificate: /etc/quadrl/keys/ca.pem, certificate: /etc/quadrl/keys/drone.pem,
        private_key: /etc/quadrl/keys/drone.key}
  allow: {command: [ground], setpoint: [ground], pose: [mocap]}
policy: /opt/quadrl/policy/models/position.onnx
vehicle: /opt/quadrl/sim/vehicles/thesis.yaml
driver: "pwm+pigpio://17,18,27,22?rate=400&calibration=/etc/quadrl/motor_calibration.yaml"
control_period_s: null
geofence: {x_m: [-2.5, 2.5], y_m: [-2.5, 2.5], altitude_m: [0, 2.5]}
pose_timeout_s: 0.04
failsafe_timeout_s: 0.5
failsafe: {action: land}             # a flown landing; or {action: descend, …}, {action: cut}
attitude_limit_rad: 1.2
arm_level_limit_rad: 0.2
log_dir: /var/log/quadrl
mavlink: {endpoint: "udpout:192.168.1.10:14550", signing_key: /etc/quadrl/keys/mavlink.key}
insecure: false
lockstep: false
status_rate_hz: 10
log_rotate_mb: 100
cpu_affinity: [3]                     # the core systemd leaves to the loop
