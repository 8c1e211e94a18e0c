"""``python -m mocap_torch.report``: the same as ``mocap-report``."""

import sys

from .cli import main

sys.exit(main())
