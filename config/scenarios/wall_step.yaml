# Simulation 1 (nominal): planar wall n = (1, 0, 0) at X_e = (0.45, 0.04, 0.45) m,
# k_e = 1e4 N/m, tool 2 kg, F_d = 0. At t = 0.1 s the reference steps 5 mm into the wall
# (the assumed surface position is off by dX_e = (0.005, 0, 0) m). The arm starts at rest
# on the real surface. Expected: the impact is absorbed, F_e returns to 0 and X to X_e.
'/**':
  ros__parameters:
    scenario_name: 'wall_step'
    duration_s: 1.5
    environment.surface: 'plane'
    environment.plane.point_m: [0.45, 0.04, 0.45]  # [m]
    environment.plane.normal: [1.0, 0.0, 0.0]
    environment.stiffness_n_per_m: [1.0e+4]  # [N/m]
    environment.switch_times_s: [0.0]  # [s]
'/**/plant':
  ros__parameters:
    tool_mass_kg: 2.0  # [kg]
    initial_position_m: [0.45, 0.04, 0.45]  # [m], on the real surface
'/**/trajectory':
  ros__parameters:
    path.type: 'hold'
    path.point_m: [0.45, 0.04, 0.45]  # [m]
    path.step_times_s: [0.1]  # [s]
    path.step_offsets_m: [0.005, 0.0, 0.0]  # [m]
    force.magnitude_n: 0.0  # [N]
'/**/controller':
  ros__parameters:
    model.tool_mass_kg: 2.0  # [kg]
