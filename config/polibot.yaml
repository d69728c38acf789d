# POLIBOT digital twin: the one robot config.
#
# Every number carries its source: a section/table/equation of the seed paper
# (Grazioso et al., Robotica 41 (2023) 3211-3232, "paper" below), a value
# derived from the paper's numbers, or "assumed" with the reason. Frames:
# base_link = midpoint of the two sprocket centres (paper Table II), x forward,
# y left, z up (REP-103). Side-view points are [x, z] in base_link, metres;
# the left/right copies sit at y = +/- track_gauge/2.
#
# Units are SI throughout (N, m, s, kg, rad); the paper's N/mm are converted.

inertia:
  mass: {value: 97.0, unit: kg, source: "paper 3.1: weighed, 'the overall robot weight is 97 kg'"}
  cog: {value: [-0.056, 0.0, -0.099], unit: m, source: "paper Table II, simulated column (x -56, y 0, z -99 mm)"}
  moments: {value: [8.1, 6.3, 10.1], unit: kg m^2, source: "paper Table III (Ixx, Iyy, Izz about the CoG); products assumed 0 (symmetric model)"}
  hull_shift: {value: [0.0, 0.0, 0.0], unit: m, source: "assumed: none; the cog_offset effect moves the hull's mass (payload, battery) by this, keeping the hull's own inertia"}
  part_masses:
    sprocket: {value: 1.5, unit: kg, source: "assumed: aluminium sprocket with hub and shaft"}
    road_wheel: {value: 0.8, unit: kg, source: "assumed: 120 mm polymer road wheel with bearings"}
    front_arm: {value: 1.4, unit: kg, source: "assumed: first (hinged) part of the front swing arm"}
    front_slider: {value: 1.2, unit: kg, source: "assumed: second (sliding) part of the front swing arm with tensioner"}
    middle_arm: {value: 0.9, unit: kg, source: "assumed: one middle swing arm"}
    rear_arm: {value: 1.0, unit: kg, source: "assumed: rear swing arm"}
  # The hull takes the rest of the mass; its CoG and inertia are solved so the
  # assembled robot has exactly the mass, CoG and inertia above (the paper's
  # hull property file is 'consistent with the real prototype', 2.1).

geometry:
  track_gauge: {value: 0.615, unit: m, source: "derived: the paper's 8 mm is 1.3 % of the track distance t (3.1)"}
  footprint: {value: [1.5, 1.0], unit: m, source: "paper 1 (footprint 1.5 x 1.0 m); used for the hull visual only"}
  ground_depth: {value: 0.30, unit: m, source: "assumed: h_O of Eq. (8), sprocket centre to the bottom of the track"}
  sprocket_pitch_radius: {value: 0.0838, unit: m, source: "derived: 0.55 m/s at 376 deg/s (paper 4.1)"}
  road_wheel_radius: {value: 0.060, unit: m, source: "assumed: the ditch depth equals it and the step height is twice it (paper 4.2, 4.3)"}
  road_wheel_width: {value: 0.10, unit: m, source: "assumed: a little narrower than the 120 mm belt"}
  hull_belly: {value: [-0.45, 0.45, -0.12, 0.30], unit: m, source: "assumed: hull underside x range, z of the underside, half width in y"}

suspension:
  shock_stiffness: {value: 12000.0, unit: N/m, source: "paper 3.2: 12 N/mm"}
  shock_damping: {value: 800.0, unit: N s/m, source: "paper 3.2: 0.8 N s/mm"}
  front:
    pivot: {value: [0.30, -0.14], unit: m, source: "assumed: hinge of the first arm part on the hull"}
    wheels_x: {value: [0.58, 0.40], unit: m, source: "assumed: first and second road wheel on the sliding part"}
    shock_hull: {value: [0.38, -0.02], unit: m, source: "assumed: upper shock mount on the hull"}
    shock_arm: {value: [0.373, -0.19], unit: m, source: "assumed: lower shock mount on the first arm part"}
    preload: {value: 180.0, unit: N, source: "paper 3.2: front shock preload 180 N"}
    static_compression: {value: 0.004, unit: m, source: "assumed: shock stroke from top-out to the design pose; tuned with the mounts so the settled hull is level (the belt tension holds this unit near top-out at rest)"}
  middle:
    pivots_x: {value: [0.05, -0.05], unit: m, source: "assumed: hinges of the two middle arms on the hull"}
    pivot_z: {value: -0.15, unit: m, source: "assumed"}
    wheels_x: {value: [0.17, -0.17], unit: m, source: "assumed: one road wheel per arm"}
    lever: {value: 0.048, unit: m, source: "assumed: upward lever of each arm carrying the shared spring-damper"}
    preload: {value: 130.0, unit: N, source: "paper 3.2: middle shock preload 130 N"}
    static_compression: {value: 0.030, unit: m, source: "assumed (see front): the middle pair carries about half the weight at rest"}
  rear:
    pivot: {value: [-0.30, -0.14], unit: m, source: "assumed"}
    wheel_x: {value: -0.52, unit: m, source: "assumed: last road wheel"}
    shock_hull: {value: [-0.45, -0.02], unit: m, source: "assumed"}
    shock_arm: {value: [-0.447, -0.20], unit: m, source: "assumed"}
    preload: {value: 0.0, unit: N, source: "paper 3.2: rear shock preload 0 N"}
    static_compression: {value: 0.016, unit: m, source: "assumed (see front)"}
  arm_range: {value: [-0.35, 0.35], unit: rad, source: "assumed: bump-stop travel of every swing arm about its design angle"}
  joint_damping: {value: 0.5, unit: N m s/rad, source: "assumed: pivot bushing friction, small beside the shocks"}

track:
  belt_width: {value: 0.120, unit: m, source: "paper 2.1: 120 mm wide"}
  belt_thickness: {value: 0.009, unit: m, source: "paper 2.1: 9 mm thick"}
  rubber_E: {value: 5.5e+6, unit: Pa, source: "paper 2.1: E = 5.5 MPa"}
  longitudinal_multiplier: {value: 100.0, unit: "-", source: "paper 2.1: steel cables, multiplier 100"}
  damping_ratio: {value: 0.01, unit: "-", source: "paper 2.1: damping = 0.01 of stiffness"}
  belt_mass: {value: 4.0, unit: kg, source: "assumed: 56 segments of rubber with steel cords per side (lumped in the hull mass; its rotation in the sprocket armature)"}
  initial_tension: {value: 150.0, unit: N, source: "paper 4: initial track tension 150 N, set by a static analysis of the tensioner length"}
  tensioner_stiffness: {value: 5000.0, unit: N/m, source: "assumed: screw-nut tensioner and belt sag compliance in series with the belt"}

contact:
  stiffness_K: {value: 2.0e+11, unit: N/m^2, source: "paper Eq. (9): K = 2.0e+5 N/mm^e with e = 2 -> 2.0e+11 N/m^2"}
  exponent_e: {value: 2.0, unit: "-", source: "paper Eq. (9)"}
  c_max: {value: 2.0e+6, unit: N s/m, source: "paper Eq. (10): 2.0e+3 N s/mm"}
  delta_max: {value: 0.001, unit: m, source: "paper Eq. (10): 1 mm"}
  mu_static: {value: 0.9, unit: "-", source: "paper 3.2.1"}
  mu_dynamic: {value: 0.7, unit: "-", source: "paper 3.2.1"}
  v_stiction: {value: 0.1, unit: m/s, source: "paper 3.2.1: stiction transition velocity"}
  v_friction: {value: 0.5, unit: m/s, source: "paper 3.2.1: friction transition velocity"}
  touch_impedance: {value: 0.0001, unit: "-", source: "derived: paper Eqs. (9)-(10) give zero force at zero penetration (K delta^e and the STEP-ramped damping vanish there), so MuJoCo's impedance (solimp d0) at touch takes its smallest value, 1e-4 (mjMINIMP), ramping to 0.95 at delta_max; with 0.9 a contact began with its whole damping force, which paper 3.2.1 says the STEP ramp is there to prevent ('preventing the damping force from being discontinuous at the onset of the contact'), and the scenario RMS values jumped 0.2-0.3 % for a 1e-6 change of the speed (< 0.05 % with 1e-4; model/contact.py)"}
  accel_bandwidth_ratio: {value: 0.5, unit: "-", source: "assumed (one octave below the mode): the scenario metrics low-pass accelerations at this fraction of the normal contact's mode frequency 1/(2 pi d_width timeconst dampratio) = 33.5 Hz -> 16.8 Hz, 48 dB down at the mode (an artefact of the clamped timeconst; the paper's Eq. (9) is ~20x stiffer) and under the 50 Hz Nyquist of the 100 Hz IMU; the paper states no IMU rate or filter (scenarios/runner.py)"}

drive:
  motor_torque_constant: {value: 0.0605, unit: N m/A, source: "assumed: 24 V brushed DC motor class of 250-350 W"}
  motor_back_emf: {value: 0.0605, unit: V s/rad, source: "assumed: equal to the torque constant in SI"}
  motor_resistance: {value: 0.18, unit: ohm, source: "assumed"}
  motor_no_load_current: {value: 1.2, unit: A, source: "assumed: friction and iron losses"}
  motor_rotor_inertia: {value: 1.2e-4, unit: kg m^2, source: "assumed"}
  gear_ratio: {value: 30.0, unit: "-", source: "assumed: 3000 rpm motor to about 1 m/s at the 83.8 mm sprocket"}
  efficiency: {value: 0.85, unit: "-", source: "assumed: eta of Eq. (11), manufacturer's average motor+gear efficiency"}
  battery_voltage: {value: 25.2, unit: V, source: "assumed: 24 V lithium pack, nominal 25.2 V"}
  battery_resistance: {value: 0.05, unit: ohm, source: "assumed: pack internal resistance"}
  electronics_current: {value: 1.5, unit: A, source: "assumed: computer, GNSS, IMU drain"}
  max_speed: {value: 1.0, unit: m/s, source: "assumed: speed limit of the robot's velocity interface"}
  max_accel: {value: 1.0, unit: m/s^2, source: "assumed: acceleration limit of the velocity interface"}
  speed_servo_gain: {value: 400.0, unit: N m s/rad, source: "assumed: stiff ideal servo for prescribed sprocket speed (paper 2.1 'prescribed angular velocity')"}
  speed_loop_kp: {value: 6.0, unit: V s/rad, source: "assumed: robot speed loop, duty per sprocket speed error"}
  speed_loop_ki: {value: 30.0, unit: V/rad, source: "assumed"}

sensors:
  imu_position: {value: [0.0, 0.0, 0.05], unit: m, source: "assumed: IMU on the top plate above base_link"}
  gps_position: {value: [0.25, 0.0, 0.45], unit: m, source: "assumed: primary antenna on the sensor frame (paper Fig. 1)"}
  gps_aux_position: {value: [-0.25, 0.0, 0.45], unit: m, source: "assumed: secondary antenna, 0.5 m baseline"}
  geodetic_origin: {value: [44.956833, 7.557210, 240.0], unit: "deg, deg, m", source: "paper Fig. 13 caption: 44 57' 24.5988\" N, 7 33' 25.956\" E; altitude assumed"}
  encoder_counts_per_rev: {value: 4096.0, unit: counts/rev, source: "assumed: 1024-line quadrature encoder on the motor shaft -> x gear ratio at the sprocket"}
  imu_accel_noise: {value: 0.02, unit: m/s^2, source: "assumed: consumer MEMS IMU white noise per sample"}
  imu_gyro_noise: {value: 0.002, unit: rad/s, source: "assumed"}
  imu_orientation_noise: {value: 0.005, unit: rad, source: "assumed: attitude filter noise"}
  gps_horizontal_noise: {value: 0.015, unit: m, source: "assumed: RTK-class, 'cm accuracy' (paper 1)"}
  gps_vertical_noise: {value: 0.03, unit: m, source: "assumed"}
  current_noise: {value: 0.1, unit: A, source: "assumed"}

simulation:
  timestep: {value: 0.0025, unit: s, source: "assumed: chosen with bench/rtf.py (stable, >20x real time on flat ground, 4 steps per control period)"}
  control_period: {value: 0.01, unit: s, source: "assumed: 100 Hz, the IMU rate of the robot interface"}
  solver_iterations: {value: 30, unit: "-", source: "assumed"}

track_ground:
  # The track-ground interaction (issue 10; polibot_sim.physics.track).  model 1 (default): MuJoCo normal
  # contacts under the belt (condim 1) plus the Janosi-Hanamoto shear law applied at every physics step; it
  # converges with the time step and moves continuously with its inputs (test/physics/test_track_shear.py).
  # model 0: the earlier per-pad modified Coulomb friction (MuJoCo friction, mu set once per control
  # period), kept selectable for comparison (bench/rtf.py); it does not converge on pivots.
  model: {value: 1, unit: "-", source: "assumed (a modelling choice, issue 10): 1 = Janosi-Hanamoto shear (Wong and Chiang, firm ground), 0 = per-pad Coulomb pads (before issue 10, ill-posed on pivots)"}
  shear_modulus_K: {value: 0.01, unit: m, source: "assumed, of the order the issue gives (centimetres): Wong's firm sand 1 cm, Chrono's SCM default 0.01 m; no verified figure for rubber belts on asphalt (physics-notes.md); a pull-slip test identifies it"}
  shear_damping_ratio: {value: 0.5, unit: "-", source: "assumed: tread hysteresis damping the robot's stick mode on its shear springs (omega = sqrt(mu_s g / K), 30 rad/s at K = 1 cm) to half critical; it vanishes in steady states"}
  shear_limit: {value: 5.0, unit: K, source: "assumed: elasto-plastic bound on the shear displacement, 5 K, where 1 - exp(-5) = 99.3 % of mu p"}
  sample_spacing: {value: 0.05, unit: m, source: "assumed: spacing of the belt's sample points along the patch (22 a side on the 1.1 m patch)"}
  lateral_mu_factor: {value: 1.0, unit: "-", source: "assumed: isotropic rubber on asphalt (1); the skid_resistance effect sets mu_t / mu across the belt"}
  contact_timeconst: {value: 0.005, unit: s, source: "derived: 2 x the default 2.5 ms step (the stiffest contact MuJoCo holds at it), fixed so the normal contact does not change with simulation.timestep"}
  unload_relaxation: {value: 0.01, unit: s, source: "assumed: time in which an unloaded belt element recovers its shear (lift-off); short beside the patch residence time l/V (2 s at 0.55 m/s)"}
  unload_load: {value: 1.0, unit: N, source: "assumed: load below which a belt point's shear recovers (a point carries about 20 N at rest); continuous in the load"}
  pad_tension_lever: {value: 1.0, unit: "-", source: "assumed: a pad's rocking stiffness is initial_tension x pad length x this (the tensioned belt keeps itself straight between the wheels; a pad turned by theta deflects the belt at its ends by theta L/2, restoring about T L theta / 2 .. T L theta); with it the belt bridges the 100 mm strip gaps (test_belt_bridges_the_strips)"}

scenarios:
  # The paper's Section 4 scenarios (polibot_sim.scenarios.runner): their physics step, and their geometry where the
  # text gives no number (its figures are not in the text).
  timestep: {value: 0.000625, unit: s, source: "derived from a convergence study of the scenario RMS values at 2.5 / 1.25 / 0.625 / 0.3125 ms: at 2.5 ms (2 steps per the 5 ms contact time constant, MuJoCo's stability limit) the locked step's last landing rebounds 8 mm numerically (RMS VA 4.6 against 3.4 at the finer steps) and the ditch's unlocked LA is 0.63 against 0.44; at 0.625 ms (8 steps per time constant) every Table V-VIII RMS is within 5 % of its value at 0.3125 ms (issue 10 closing figures)"}
  ditch_length: {value: 0.90, unit: m, source: "derived from paper 4.2 (Fig. 19's numbers are not in the text): the ditch is 'shorter than the longitudinal wheelbase' (front to rear road wheel, 1.10 m here) and the robot 'must start climbing out of the ditch', so its front must drop in: longer than the front road wheel's front rim ahead of the CoG (0.58 + 0.06 + 0.056 = 0.70 m; at the former 0.60 m the nose landed on the far edge); the middle of that interval, (0.70 + 1.10) / 2"}
  iso_top_frequency: {value: 4.0, unit: cycles/m, source: "assumed (Fig. 24 gives no band, and polibot-parameters.md lists it as not in the paper; the text gives class F and the RMS 0.0383 m, which fix the band's low end, 1 / 10 m, and hardly its top: sigma^2 = G_d(n0) n0^2 (1/n1 - 1/n2)): 0.25 m waves, the same as the iso terrain's default (terrains.ISO_N2); shorter waves are bridged by the belt under its wheels (scenario --sensitivity moves it)"}
  iso_height_step: {value: 0.01, unit: m, source: "derived from a convergence study of the ISO run's RMS in the height field's step (finer where 6 samples on the band's shortest wave need it): locked 0.832 / 0.714 / 0.685 / 0.682 m/s^2 at 40 / 20 / 10 / 5 mm, unlocked 0.644 / 0.633 / 0.632 / 0.636; the linear field's kinks pass at v / dx, 50 Hz at 10 mm, out of the 16.8 Hz bandwidth (test_iso_rms_converges_in_the_height_field_step)"}
  unknowns:
    # What Tables V-VIII depend on and the paper's text does not give: the range each input could take.
    # `polibot-sim scenario --sensitivity` moves each over its range, one at a time, and prints how far each table
    # entry moves beside the paper's (polibot_sim.scenarios.sensitivity).  The RMS window (event or whole run) is the
    # other unknown; it is not a number.
    accel_bandwidth_ratio: {value: [0.25, 1.0], unit: "-", source: "assumed: from two octaves below the normal contact's mode to the mode itself (the nominal, 0.5, is one octave below); the paper states no output step or filter for its accelerations"}
    contact_timeconst: {value: [0.0025, 0.01], unit: s, source: "assumed: half to twice the nominal 5 ms (4 to 16 scenario steps a time constant; the paper's Eq. (9) is stiffer still, but below 2.5 ms the scenario step would have to shrink); the bandwidth is held at its nominal Hz, so the stiffness moves alone, though at 10 ms the contact mode itself (16.8 Hz) sits at that cutoff and passes at -3 dB"}
    joint_damping: {value: [0.05, 5.0], unit: N m s/rad, source: "assumed: a decade either side of the nominal pivot damping 0.5 (the paper names no pivot friction; its arms see only the shocks and the belt)"}
    pad_tension_lever: {value: [0.5, 1.0], unit: "-", source: "derived from its own source: a pad turned by theta restores T L theta / 2 .. T L theta"}
    ditch_length: {value: [0.70, 1.10], unit: m, source: "derived from paper 4.2: the interval the ditch_length source gives (the nose must drop in; shorter than the wheelbase)"}
    iso_top_frequency: {value: [2.8, 21.0], unit: cycles/m, source: "derived: from the top of the band ISO 8608 reports its PSDs over (2.83 cycles/m; 2.8 on the profile's 0.1 cycles/m bins) to one wave a segment of the paper's belt, 56 segments on a loop of 2.4-2.7 m here (Track.design_length, Track.loop_length): 4.3-4.8 cm, 21-23.5 cycles/m; a generous top, since a chain of pitch p follows waves down to about 2 p (10.5 cycles/m) and bridges shorter ones"}

soils:
  # Deformable soils (issue 22; polibot_sim.physics.terramechanics): Bekker p = (k_c/b + k_phi) z^n, Mohr-Coulomb
  # c + p tan(phi) developed by Janosi-Hanamoto over K, and Wong's unloading/reloading line of stiffness
  # k_u = k0 + A_u z_u (Theory of Ground Vehicles, ch. 2).  The robot's belt width and patch length stay in
  # track/geometry; a soil holds only what belongs to the soil.  Wong's table (physics-notes.md, "Deformable soil";
  # the same rows as reproduced in NASA TM-20250006958) is in kN/m^(n+1), kN/m^(n+2), kPa and deg: here x 1000 to
  # N/m^(n+1), N/m^(n+2) and Pa, and deg to rad.  The one repetitive-loading figure found is Wong's for LETE sand,
  # A_u = 503,000 kN/m^4 (secondary reproductions of Wong; no k0 or other soils' figures found): every soil takes
  # that A_u, and each k0 is argued in its source.  Name a soil with the ROS parameter `soil` (`none`: firm ground).
  dry_sand:
    n: {value: 1.1, unit: "-", source: "derived: Wong's table, dry sand (Land Locomotion Lab), n 1.1"}
    k_c: {value: 990.0, unit: N/m^(n+1), source: "derived: Wong's table, dry sand, k_c 0.99 kN/m^2.1 x 1000"}
    k_phi: {value: 1.52843e+6, unit: N/m^(n+2), source: "derived: Wong's table, dry sand, k_phi 1528.43 kN/m^3.1 x 1000 (physics-notes.md rounds it to 1528.4); 4.1 mm at 3.6 kPa under a 0.12 m belt"}
    c: {value: 1040.0, unit: Pa, source: "derived: Wong's table, dry sand, c 1.04 kPa"}
    phi: {value: 0.488692, unit: rad, source: "derived: Wong's table, dry sand, phi 28 deg"}
    K: {value: 0.025, unit: m, source: "assumed: Wong's K of loose sand, 2.5 cm (physics-notes.md: 1 cm firm sand, 2.5 cm loose sand); this sand's small k_c and its 4 mm sinkage at 3.6 kPa make it loose rather than firm"}
    k0: {value: 0.0, unit: N/m^3, source: "assumed: 0, a dry cohesionless sand has no stiffness at zero sinkage; k_u = A_u z_u then grows with the sinkage as Wong describes (2.0e6 Pa/m after the 4.1 mm static sinkage: 1.8 mm of it rebounds, 2.3 mm stays as rut)"}
    A_u: {value: 5.03e+8, unit: N/m^4, source: "assumed: Wong's figure for LETE sand, 503,000 kN/m^4 x 1000, taken for this other dry sand (both dry, cohesionless sands); no figure found for the Land Locomotion Lab sand"}
  sandy_loam:
    n: {value: 0.9, unit: "-", source: "derived: Wong's table, sandy loam (Michigan, Strong and Buchele) at 11 % moisture, n 0.9"}
    k_c: {value: 52530.0, unit: N/m^(n+1), source: "derived: Wong's table, sandy loam 11 %, k_c 52.53 kN/m^1.9 x 1000 (physics-notes.md: 52.5)"}
    k_phi: {value: 1.12797e+6, unit: N/m^(n+2), source: "derived: Wong's table, sandy loam 11 %, k_phi 1127.97 kN/m^2.9 x 1000 (physics-notes.md: 1128.0); 1.2 mm at 3.6 kPa under a 0.12 m belt"}
    c: {value: 4830.0, unit: Pa, source: "derived: Wong's table, sandy loam 11 %, c 4.83 kPa"}
    phi: {value: 0.349066, unit: rad, source: "derived: Wong's table, sandy loam 11 %, phi 20 deg"}
    K: {value: 0.01, unit: m, source: "assumed: Wong's K of firm sand, 1 cm (physics-notes.md); a fairly dry (11 %) sandy loam, firm rather than loose; the soil_shear effect fits it"}
    k0: {value: 4.0e+7, unit: N/m^3, source: "assumed: 4e7 Pa/m, Chrono SCM's soft elastic stiffness (no measured basis there), and the elastic settlement of a strip of the 0.12 m belt on a half-space of E about 9 MPa (loams 5-20 MPa): k = E / (b (1 - nu^2) I), nu 0.3, I about 2; with k0 = 0 the 1.2 mm static sinkage of this n < 1 soil would rebound in full and leave no rut"}
    A_u: {value: 5.03e+8, unit: N/m^4, source: "assumed: Wong's figure for LETE sand, 503,000 kN/m^4 x 1000 (the only one found; a sandy loam is mostly sand)"}
  clayey_soil:
    n: {value: 0.5, unit: "-", source: "derived: Wong's table, clayey soil (Thailand) at 38 % moisture, n 0.5"}
    k_c: {value: 13190.0, unit: N/m^(n+1), source: "derived: Wong's table, clayey soil 38 %, k_c 13.19 kN/m^1.5 x 1000 (physics-notes.md: 13.2)"}
    k_phi: {value: 692150.0, unit: N/m^(n+2), source: "derived: Wong's table, clayey soil 38 %, k_phi 692.15 kN/m^2.5 x 1000 (physics-notes.md: 692.2); 0.02 mm at 3.6 kPa under a 0.12 m belt"}
    c: {value: 4140.0, unit: Pa, source: "derived: Wong's table, clayey soil 38 %, c 4.14 kPa"}
    phi: {value: 0.226893, unit: rad, source: "derived: Wong's table, clayey soil 38 %, phi 13 deg"}
    K: {value: 0.006, unit: m, source: "assumed: Wong's K of compacted clay, 0.6 cm (physics-notes.md); this wet (38 %) clay may shear over a longer K, which the soil_shear effect fits"}
    k0: {value: 4.0e+7, unit: N/m^3, source: "assumed: as sandy_loam's k0 (Chrono SCM's soft elastic stiffness; elastic settlement of the 0.12 m belt strip on E about 9 MPa); at this soil's 0.02 mm static sinkage the 3.6 kPa would rebound 0.09 mm, more than it sank, so the robot's mean pressure leaves no rut; one is left past about 0.4 mm (16 kPa, under a road wheel)"}
    A_u: {value: 5.03e+8, unit: N/m^4, source: "assumed: Wong's figure for LETE sand, 503,000 kN/m^4 x 1000 (the only one found)"}
  snow:
    n: {value: 1.6, unit: "-", source: "derived: Wong's table, snow (U.S.), n 1.6"}
    k_c: {value: 4370.0, unit: N/m^(n+1), source: "derived: Wong's table, snow (U.S.), k_c 4.37 kN/m^2.6 x 1000"}
    k_phi: {value: 196720.0, unit: N/m^(n+2), source: "derived: Wong's table, snow (U.S.), k_phi 196.72 kN/m^3.6 x 1000 (physics-notes.md: 196.7); 74 mm at 3.6 kPa under a 0.12 m belt"}
    c: {value: 1030.0, unit: Pa, source: "derived: Wong's table, snow (U.S.), c 1.03 kPa"}
    phi: {value: 0.34383, unit: rad, source: "derived: Wong's table, snow (U.S.), phi 19.7 deg"}
    K: {value: 0.025, unit: m, source: "assumed: Wong's K of fresh snow, 2.5 cm (physics-notes.md)"}
    k0: {value: 0.0, unit: N/m^3, source: "assumed: 0 as for dry sand (loose, nearly cohesionless); compacted snow hardly rebounds: k_u = A_u z_u = 3.7e7 Pa/m after the 74 mm static sinkage, 0.1 mm of rebound"}
    A_u: {value: 5.03e+8, unit: N/m^4, source: "assumed: Wong's figure for LETE sand, 503,000 kN/m^4 x 1000 (the only one found); snow compaction is densification, mostly permanent, which this stiff line keeps"}
  vineyard_loam:
    # Argued, not measured: no bevameter figures for a vineyard soil were found.  Inter-rows of NW Italian hillside
    # vineyards are loams to silt loams (Ferrero et al. 2005, Soil & Tillage Research 84(2) 127-138: silt loam,
    # crawler-tractor traffic, grass-covered and tilled inter-rows; Capello et al. 2019, Water 11(10) 2118: Alto
    # Monferrato, tractor passes compact the inter-rows), trafficked in the same ruts many times a season, so their
    # surface is firm.  Of Wong's measured loams, Grenville loam (24 % moisture, measured in the field by Wong's group)
    # is the firm, undisturbed field loam with n about 1; it is taken here whole.  After rain the soil is softer:
    # clayey_soil and sandy_loam bracket it.
    n: {value: 1.01, unit: "-", source: "assumed: a vineyard inter-row taken as Grenville loam (24 % moisture), Wong's table (as reproduced in NASA TM-20250006958), n 1.01; see the section's note"}
    k_c: {value: 60.0, unit: N/m^(n+1), source: "assumed: as Grenville loam, k_c 0.06 kN/m^2.01 x 1000 (derived unit conversion)"}
    k_phi: {value: 5.88e+6, unit: N/m^(n+2), source: "assumed: as Grenville loam, k_phi 5880 kN/m^3.01 x 1000; 0.66 mm at 3.6 kPa under a 0.12 m belt"}
    c: {value: 3100.0, unit: Pa, source: "assumed: as Grenville loam, c 3.1 kPa"}
    phi: {value: 0.520108, unit: rad, source: "assumed: as Grenville loam, phi 29.8 deg"}
    K: {value: 0.01, unit: m, source: "assumed: 1 cm, between Wong's compacted clay (0.6 cm) and loose sand (2.5 cm), as for firm sand: a trafficked, partly grassed loam; the soil_shear effect fits it"}
    k0: {value: 4.0e+7, unit: N/m^3, source: "assumed: as sandy_loam's k0 (Chrono SCM's soft elastic stiffness; elastic settlement of the 0.12 m belt strip on E about 9 MPa, within the 5-20 MPa of loams)"}
    A_u: {value: 5.03e+8, unit: N/m^4, source: "assumed: Wong's figure for LETE sand, 503,000 kN/m^4 x 1000 (the only one found)"}

soil_contact:
  # How the soil law (polibot_sim.physics.soil, issue 22) meets MuJoCo; the soils themselves are under soils:.
  grid_spacing: {value: 0.02, unit: m, source: "assumed: the rut grid's cell, 6 cells across the 0.12 m belt and about one per belt sample point along it (0.05 m); halving it moves the static sinkage and the drive by less than the tests' bounds (test/physics/test_soil.py)"}
  layer_depth: {value: 0.25, unit: m, source: "assumed: depth of the deformable layer over the rigid bed the terrain's geometry is lowered to (a plough pan); deeper than any named soil's sinkage under a road wheel (snow: about 0.2 m), so the bed is never reached on them"}
  yield_time: {value: 0.1, unit: s, source: "assumed: the lag with which the soil takes up a change of its contact pressure (a consolidation time; soils consolidate over milliseconds to seconds). Numerically it is the under-relaxation of the soil's surface against MuJoCo's contact, updated once a control period T: stable while (1 - exp(-T/tau)) (1 + k_contact / k_u) < 2, k_u the rebound stiffness; at 0.02 s the end pads on dry sand (k0 0, soft rebound) rang period to period by 20 % of their load, at 0.05 s by 0.2 %, at 0.1 s not at all (test_static_sinkage_is_bekkers_closed_form_for_each_pads_pressure)"}
  v_resist: {value: 0.01, unit: m/s, source: "assumed: speed over which the compaction resistance builds up from rest (tanh(v / v_resist)), so a robot at rest on soil feels none; 2 % of the 0.5 m/s drive speed"}
  shear_relaxation: {value: 1.0, unit: s, source: "assumed: on soil the belt between the road wheels lies in its rut on the soil it has sheared, so the shear it carries crosses the gaps between the wheels instead of being released as on firm ground, where the belt lifts off (track_ground.unload_relaxation, 0.01 s); 1 s is the longest the shear law allows, beside the 0.4 s a belt point takes to cross a 0.2 m gap at 0.5 m/s. Measured (test_towed_at_high_slip_the_traction_follows_wong): traction / Wong with the model's pressure at slips 0.03 / 0.10 / 0.30 / 0.60 is 0.91 / 0.89 / 0.95 / 0.95 at 0.01 s, 0.95 / 0.99 / 0.99 / 0.98 at 1 s"}
  rut_height: {value: 0.02, unit: m, source: "assumed: how far above the floor of its rut a point of the belt's bottom run, behind the front of its contact, still lies on the soil it sheared and takes up the slip (Wong's j = i x along the whole contact; polibot_sim.physics.soil, SoilLaw._rut_share): full share at the floor, none 20 mm above it. The model's rigid pads stand up to 16 mm above the rut between the front idler's contact and the first road wheel on dry sand, where a tensioned belt lies on the soil; the idlers and the return run are tens of cm up. Measured (test_towed_on_each_named_soil_the_traction_follows_wong, T 8 s): dry sand's traction / Wong at 3 / 10 % slip 0.77 / 0.82 without it, 0.94 / 1.03 with it"}
