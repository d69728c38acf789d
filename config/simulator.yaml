# Parameters of the simulator node, generated from polibot_sim/nodes/sim_params.py; do not edit, run
#   python -m polibot_sim.nodes.sim_params > config/simulator.yaml
# [...] = what a value must be; rt = settable at run time (set_parameters).  Use:
#   python -m polibot_sim.nodes.simulator --ros-args --params-file config/simulator.yaml
simulator:
  ros__parameters:
    config: ""  # robot config file (YAML with value/unit/source leaves); empty = the bundled config/polibot.yaml
    terrain: flat  # terrain: a 1-D terrain of polibot_sim.terrain.make_terrain (flat, strips, bump, ditch, step, iso: the paper's 10 m ISO profile, slope), or iso_a .. iso_h: the ISO 8608 2-D field of that class, of any extent (a height field that follows the robot), or vineyard: the shipped world config/worlds/vineyard.yaml
    world: ""  # a world YAML file (polibot_sim.terrain.vineyard: rows of posts, headlands, slopes, ISO roughness, a PNG or GeoTIFF heightmap; its origin, if any, is the geodetic origin's default); empty = the terrain parameter's ground; given, it stands for terrain
    soil: none  # deformable soil under the belts (Bekker-Wong, polibot_sim.physics.soil): 'none' = firm ground, or a soil named in the robot config's soils: section (ros2 param describe lists them); the twin is built on it at start ['none' or a name in the robot config's soils: section]
    suspension: unlocked  # suspension: 'unlocked' (swing arms free) or 'locked' (rigid) [one of 'unlocked', 'locked']
    initial_pose:
      x: -0.7  # initial x of base_link in odom, m (the terrains place their features for a start at -0.7 m; on a 2-D world the default is the world's start) [a finite number in [-10000, 10000] m]
      y: 0.0  # initial y of base_link in odom, m (the 1-D terrains' height fields are 2 m wide about y = 0; a 2-D world has no such bound; its default there is the world's start) [a finite number in [-10000, 10000] m]
      yaw: 0.0  # initial heading, rad, ENU (0 = facing east, counter-clockwise positive; on a 2-D world the default is the world's start) [a finite number in [-3.14159, 3.14159] rad]
    origin:
      latitude: 44.956833  # geodetic latitude of the odom/map origin, deg WGS84 [a finite number in [-90, 90] deg]
      longitude: 7.55721  # geodetic longitude of the odom/map origin, deg WGS84 [a finite number in [-180, 180] deg]
      altitude: 240.0  # ellipsoidal height of the odom/map origin, m WGS84 [a finite number in [-500, 9000] m]
    noise: true  # add the config's Gaussian sensor noise (false = exact physics values; encoders still quantise)
    seed: 0  # seed of the sensor noise generator [an integer in [0, 2147483647]]
    rates:
      imu: 100.0  # /imu/data rate, Hz of simulation time (0 = off) [a finite number in [0, 1000] Hz]
      gps: 10.0  # /gps/fix and /gps/aux/fix rate, Hz of simulation time (0 = off) [a finite number in [0, 1000] Hz]
      joint_states: 50.0  # /joint_states rate, Hz of simulation time (0 = off) [a finite number in [0, 1000] Hz]
      motors_current: 50.0  # /motors/current rate, Hz of simulation time (0 = off) [a finite number in [0, 1000] Hz]
      battery: 10.0  # /battery rate, Hz of simulation time (0 = off) [a finite number in [0, 1000] Hz]
      ground_truth: 50.0  # /ground_truth/odom rate, Hz of simulation time (0 = off) [a finite number in [0, 1000] Hz]
      clock: 100.0  # /clock rate, Hz of simulation time (at most one per control period; 0 = off) [a finite number in [0, 1000] Hz]
      display: 2.0  # how often the scene for viewers is looked at, Hz of simulation time: /terrain/markers re-centred on the robot when it is half the fine square from the centre (at most twice a wall second), /ground_truth/path and /gps/path when they grew (0 = none of them) [a finite number in [0, 1000] Hz]
    cmd_timeout: 0.5  # command watchdog, s (of the clock cmd_timeout_clock names): no /cmd_vel or /motors/pwm for this long drives the motors to zero [a finite number in [0.01, 3600] s; rt]
    cmd_timeout_clock: wall  # clock of the command watchdog: 'wall' (real time at any real_time_factor, as the robot's own watchdog) or 'sim' (simulation time) [one of 'wall', 'sim']
    cmd_vel_stamped: false  # subscribe /cmd_vel as geometry_msgs/TwistStamped instead of Twist
    speed_control: servo  # how /cmd_vel drives the tracks: 'pi' = the robot's PI speed loop giving a PWM duty through the DC motor model; 'servo' = the twin's ideal sprocket speed servo [one of 'pi', 'servo']
    real_time_factor: 1.0  # simulation pace: 1 = wall clock, r > 0 = r times faster, 0 = as fast as possible [a finite number in [0, 1000]; rt]
    diagnostics_period: 5.0  # wall-clock seconds between real-time-factor log lines and /diagnostics messages [a finite number in [0.01, 3600] s; rt]
    drive_source: commands  # what drives the sprockets: 'commands' (/cmd_vel, /motors/pwm) or 'joint_states' (a replayed bag's encoder angles on drive_topic, following the replayed /clock) [one of 'commands', 'joint_states']
    drive_topic: /field/joint_states  # joint_states mode: the replayed sensor_msgs/JointState to follow
    init_fix_topic: /field/gps/fix  # joint_states mode: the replayed fixes; the first valid one (status >= 0) is the initial position and the geodetic origin
    init_imu_topic: /field/imu/data  # joint_states mode: the replayed IMU; its heading at the first valid fix is the initial heading
    drive_timeout: 0.25  # joint_states mode: s of replayed clock past the newest encoder sample after which the sprockets are stopped rather than waited for [a finite number in [0.01, 3600] s]
    display:
      spacing: 0.1  # /terrain/markers: the ground mesh's node spacing near the robot, m [a finite number in [0.05, 1] m]
      fine_half_size: 2.0  # /terrain/markers: half size of the square around the robot meshed at display.spacing, m (beyond, levels of 3 cells each twice as long as the last level's) [a finite number in [1, 5] m]
      half_size: 50.0  # /terrain/markers: half size of the meshed window around the robot (clipped to the world), m [a finite number in [10, 1000] m]
