# Fig. 6 set-up of the paper: a small and a large fold, the experimental rig of ref. [49].
# E = 100 kPa, G = 33.96 mN, mu = 0.2293, R = 5.5 mm, L = 15 mm, H = 0.69 mm,
# x_b1 = 12.66 mm, h1 = 1.67 mm, w1 = 1.665 mm, x_b2 = 62.66 mm, h2 = 2.34 mm, w2 = 1.545 mm.
# Other values (masses, springs) are Table 1.
/**:
  ros__parameters:
    capsule:
      radius: 0.0055
      length: 0.015
      inner_mass: 0.0018
      shell_mass: 0.00167
    spring:
      stiffness: 62.0
      damping: 0.0156
      front_stiffness: 27900.0
      rear_stiffness: 53500.0
      front_gap: 0.0016
      rear_gap: 0.0
    tissue:
      young_modulus: 100000.0
      thickness: 0.00069
      friction: 0.2293
    gravity: 9.81
    weight: 0.03396
    folds:
      position: [0.01266, 0.06266]
      height: [0.00167, 0.00234]
      half_width: [0.001665, 0.001545]

capsule_simulator:
  ros__parameters:
    contact_model: "G"
    initial_position: 0.0
    publish_rate: 1000.0
    real_time_factor: 1.0

coil_driver:
  ros__parameters:
    amplitude: 0.0
    frequency: 20.0
    duty_cycle: 0.5
    enabled: true
