"""``python -m blfanbg_ros.bench ping|pong|pingpong|lockstep`` (children of ``blfanbg bench``)."""
import sys

from blfanbg_ros.bench.bench import child_main

sys.exit(child_main())
