# Simulation 3, robustness variant (Figs. 19-25): as sine_surface, but the true tool is
# 10 kg (the controller assumes 2 kg) and every joint has friction
# tau_f = 0.8 qd + 0.5 sign(qd) [N m]; the stiffness stays constant and known.
'/**':
  ros__parameters:
    scenario_name: 'sine_surface_robust'
    duration_s: 6.0
    environment.surface: 'sine'
    environment.sine.x_es_m: 0.2  # [m]
    environment.sine.amplitude_m: 0.03  # [m]
    environment.sine.period_m: 0.3  # [m]
    environment.sine.z_es_m: 0.0  # [m]
    environment.stiffness_n_per_m: [1.0e+4]  # [N/m]
    environment.switch_times_s: [0.0]  # [s]
'/**/plant':
  ros__parameters:
    tool_mass_kg: 10.0  # [kg], true tool
    viscous_friction_n_m_s: [0.8, 0.8, 0.8]  # [N m s/rad]
    coulomb_friction_n_m: [0.5, 0.5, 0.5]  # [N m]
    initial_position_m: [0.17401923788646684, 0.3, 0.2]  # [m], A on the surface
'/**/trajectory':
  ros__parameters:
    path.type: 'surface_sweep'
    path.start_m: [0.175, 0.3, 0.2]  # [m]
    path.end_z_m: 0.5  # [m]
    path.speed_m_per_s: 0.05  # [m/s]
    force.magnitude_n: 5.0  # [N]
    force.direction: 'surface_normal'
'/**/controller':
  ros__parameters:
    model.tool_mass_kg: 2.0  # [kg]
