# Simulation 2 (nominal): a circle on the plane through (0.424, 0.3, 0) m with
# n = (cos(pi/4), 0, -sin(pi/4)), T = 8 s, F_d = 5 N along n, k_e = 1e4 N/m, tool 2 kg known,
# no friction. The printed path leaves the plane by up to 4.2 mm (x and z amplitudes
# differ); the arm starts at rest at the projection of X_d(0) on the plane.
'/**':
  ros__parameters:
    scenario_name: 'tilted_circle'
    duration_s: 8.0
    environment.surface: 'plane'
    environment.plane.point_m: [0.424, 0.3, 0.0]  # [m]
    environment.plane.normal: [0.7071067811865476, 0.0, -0.7071067811865476]
    environment.stiffness_n_per_m: [1.0e+4]  # [N/m]
    environment.switch_times_s: [0.0]  # [s]
'/**/plant':
  ros__parameters:
    tool_mass_kg: 2.0  # [kg]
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
