import os

import warp as wp

wp.config.quiet = True
# every test process gets its own ROS domain so node tests never talk to other runs
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
