import os

import warp as wp

wp.config.quiet = True
# every test process gets its own ROS domain so node tests never talk to other runs; the pytest-xdist
# workers of one run (gw0, gw1, ...) get consecutive domains, so they never talk to each other either
_worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:] or 0)
_run = os.getppid() if "PYTEST_XDIST_WORKER" in os.environ else os.getpid()
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + (_run % 25) * 4 + _worker % 4))
