# Simulation 3 (nominal): the sine surface x_e = 0.2 + 0.03 sin(2 pi z / 0.3) m, swept from
# A = (0.175, 0.3, 0.2) m to B = (0.175, 0.3, 0.5) m along the surface at dz/dt = 0.05 m/s,
# |F_d| = 5 N along the local normal, k_e = 1e4 N/m constant and known, tool 2 kg known.
'/**':
  ros__parameters:
    scenario_name: 'sine_surface'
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
    tool_mass_kg: 2.0  # [kg]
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
