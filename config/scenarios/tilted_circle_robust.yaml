# Simulation 2, robustness variant (Figs. 12-18): true tool 10 kg (the controller assumes
# 2 kg), joint friction tau_f = 0.8 qd + 0.5 sign(qd) [N m], and the stiffness switching
# 1e4 -> 4e4 -> 2e4 -> 3e4 N/m every T/4 = 2 s (the paper gives no switch times).
'/**':
  ros__parameters:
    scenario_name: 'tilted_circle_robust'
    duration_s: 8.0
    environment.surface: 'plane'
    environment.plane.point_m: [0.424, 0.3, 0.0]  # [m]
    environment.plane.normal: [0.7071067811865476, 0.0, -0.7071067811865476]
    environment.stiffness_n_per_m: [1.0e+4, 4.0e+4, 2.0e+4, 3.0e+4]  # [N/m]
    environment.switch_times_s: [0.0, 2.0, 4.0, 6.0]  # [s]
'/**/plant':
  ros__parameters:
    tool_mass_kg: 10.0  # [kg], true tool
    viscous_friction_n_m_s: [0.8, 0.8, 0.8]  # [N m s/rad]
    coulomb_friction_n_m: [0.5, 0.5, 0.5]  # [N m]
    initial_position_m: [0.527, 0.3, 0.103]  # [m], X_d(0) projected on the plane
'/**/trajectory':
  ros__parameters:
    path.type: 'ellipse'
    path.center_m: [0.424, 0.3, 0.0]  # [m]
    path.cos_amplitude_m: [0.106, 0.0, 0.1]  # [m]
    path.sin_amplitude_m: [0.0, 0.15, 0.0]  # [m]
    path.period_s: 8.0  # [s]
    force.magnitude_n: 5.0  # [N]
    force.direction: 'surface_normal'
'/**/controller':
  ros__parameters:
    model.tool_mass_kg: 2.0  # [kg]
