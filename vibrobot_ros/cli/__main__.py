"""Allow ``python -m vibrobot_ros.cli``."""

import sys

from . import main

sys.exit(main())
