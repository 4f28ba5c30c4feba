# hetfluid node parameters, for --params-file (ros2 run hetfluid_ros hetfluid_node --ros-args --params-file F,
# or ros2 launch hetfluid_ros hetfluid.launch.py params_file:=F). The values are the defaults; msg_docs/parameters.md
# describes each one (hetfluid_node --help lists them too). Solver parameters (solver.*, broad_phase) default to
# the scene's values; add one to override it, e.g. solver.spacing: 0.02
# Generated: python -c "from hetfluid_ros.ros.parameters import params_file_text; print(params_file_text(), end='')"
/**:
  ros__parameters:
    scene: "demo"  # built-in scene name (hydrostatic, dam_break, demo) or a YAML scene file
    device: "auto"  # auto | cpu | cuda:N (auto: first CUDA device, else cpu)
    frame_id: "world"  # frame of every output and of every accepted input pose
    publish.cloud_rate: 30.0  # ~/fluid/points rate in simulated time (0 = off; capped at the frame rate) [Hz]
    publish.poses_rate: 60.0  # ~/bodies/poses, ~/bodies/markers, /tf, ~/bodies/odometry, ~/bodies/wrenches and ~/probes/* rate in simulated time (0 = off; capped at the frame rate) [Hz]
    publish.status_rate: 2.0  # ~/status rate in wall time (request results are published at once) [Hz]
    publish.rigid_points: false  # also publish ~/rigid/points (rigid sphere centres) at the cloud rate
    publish.cloud_decimation: 1  # publish every N-th fluid particle
    publish_clock: true  # publish /clock (simulated time, the time of every stamp) for nodes with use_sim_time
    real_time_factor: 1.0  # pace simulated time to wall time x this factor (0 = as fast as possible)
    duration: 0.0  # stop after this much simulated time and exit (0 = run until shut down) [s]
    mcap.path: ""  # record every output and every applied input to this MCAP file (empty = off; an existing file is refused)
    mcap.flush_interval_s: 1.0  # longest a recorded message waits before it reaches the file: at most this much is lost if the node is killed (SIGKILL, crash); smaller compresses worse [s]
    max_spheres_per_body: 20000  # largest sphere count one body may be discretised into (a spawn needing more is rejected)
    start_paused: false  # start paused (use ~/pause or ~/step)
    budget.max_particles: 5000000  # most particles (fluid plus static boundary samples) the scene and ~/fluid/add may make; a request over it is rejected before allocating
    budget.max_bodies: 10000  # most rigid bodies (static and dynamic) the scene and ~/spawn may make
    budget.memory_headroom_mib: 1024.0  # memory that must stay free after a request's estimated allocation (host RAM; device memory on CUDA) [MiB]
