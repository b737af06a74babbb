"""``python -m capsule_ros.cli``: the same as ``capsule-ros``."""
import sys

from . import main

sys.exit(main())
