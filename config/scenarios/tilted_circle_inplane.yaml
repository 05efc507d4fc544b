# Not in the paper: tilted_circle with the circle exactly in the tilted plane, a circle of
# radius 0.15 m whose x and z amplitudes are both 0.15 cos(pi/4) = 0.10607 m (the paper
# prints 0.106 and 0.1, so its path leaves the plane by up to 4.2 mm). It separates the
# controller's behaviour from that path error.
'/**':
  ros__parameters:
    scenario_name: 'tilted_circle_inplane'
    duration_s: 8.0
    environment.surface: 'plane'
    environment.plane.point_m: [0.424, 0.3, 0.0]  # [m]
    environment.plane.normal: [0.7071067811865476, 0.0, -0.7071067811865476]
    environment.stiffness_n_per_m: [1.0e+4]  # [N/m]
    environment.switch_times_s: [0.0]  # [s]
'/**/plant':
  ros__parameters:
    tool_mass_kg: 2.0  # [kg]
    initial_position_m: [0.5300660171779821, 0.3, 0.10606601717798213]  # [m], X_d(0), on the plane
'/**/trajectory':
  ros__parameters:
    path.type: 'ellipse'
    path.center_m: [0.424, 0.3, 0.0]  # [m]
    path.cos_amplitude_m: [0.10606601717798213, 0.0, 0.10606601717798213]  # [m]
    path.sin_amplitude_m: [0.0, 0.15, 0.0]  # [m]
    path.period_s: 8.0  # [s]
    force.magnitude_n: 5.0  # [N]
    force.direction: 'surface_normal'
'/**/controller':
  ros__parameters:
    model.tool_mass_kg: 2.0  # [kg]
