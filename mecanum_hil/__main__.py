"""``python -m mecanum_hil`` is ``mecanum-hil``."""

import sys

from mecanum_hil.deploy.entry import main

sys.exit(main())
