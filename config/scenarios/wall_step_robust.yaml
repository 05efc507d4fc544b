# Simulation 1, robustness variant (Figs. 7-10): as wall_step, but the true tool is 10 kg
# (the controller still assumes 2 kg) and k_e = 5e4 N/m; gains unchanged (Routh limit
# 9e4 N/m). The reference steps 5 mm into the wall at t = 0.1 s.
'/**':
  ros__parameters:
    scenario_name: 'wall_step_robust'
    duration_s: 1.5
    environment.surface: 'plane'
    environment.plane.point_m: [0.45, 0.04, 0.45]  # [m]
    environment.plane.normal: [1.0, 0.0, 0.0]
    environment.stiffness_n_per_m: [5.0e+4]  # [N/m]
    environment.switch_times_s: [0.0]  # [s]
'/**/plant':
  ros__parameters:
    tool_mass_kg: 10.0  # [kg], true tool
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
