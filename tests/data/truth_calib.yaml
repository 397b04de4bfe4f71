# A joint that differs from config/joint.yaml in everything `cdpsctl calibrate` identifies
# (tests/test_calibration_sim.py, tools/calibration_report).
joint:
  # the pose the simulated joint starts in, where `cdpsctl home --fixture` pins it: the configured
  # home, given here so that a calibrated configuration (whose home_lift is its pretension lift)
  # does not move the plant's start
  home_lift: 50 mm
  platform: {mass: 0.5 kg}            # as configured; given so that a calibrated configuration does not change it
  spring: {rate: 2.2 N/mm, free_length: 130 mm}   # the belief: 2.0 N/mm, 134.92 mm (solved)
  payload: {mass: 0.25 kg, com_along_shaft: 30 mm}
cables:
  - {name: "1", axial_rigidity: 3800 N}
  - {name: "2", axial_rigidity: 5600 N}
  - {name: "3", axial_rigidity: 4200 N}
  - {name: "4", axial_rigidity: 3300 N}
drives:
  nodes:
    - {cable: "1", zero_length: 145.048 mm}   # the belief: 144.748 mm (home) on every drive
    - {cable: "2", zero_length: 144.548 mm}
    - {cable: "3", zero_length: 144.898 mm}
    - {cable: "4", zero_length: 144.748 mm}   # as believed (given, as the others: independent of a calibration)
plant:
  platform: {com_along_shaft: 0 mm}   # at o, as configured
  cables:
    - {name: "1", routing_length: 10 mm, hole_friction: 0.03}
    - {name: "2", routing_length: 10 mm, hole_friction: 0.03}
    - {name: "3", routing_length: 10 mm, hole_friction: 0.03}
    - {name: "4", routing_length: 10 mm, hole_friction: 0.03}
