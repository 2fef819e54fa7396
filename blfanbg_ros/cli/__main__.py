"""``python -m blfanbg_ros.cli``."""
import sys

from blfanbg_ros.cli.main import main

sys.exit(main())
