"""`python -m controller.cli` = `gimbal-controller`."""

import sys

from controller.cli import main

sys.exit(main())
