"""``python -m deploy`` is ``mecanum-hil``."""

import sys

from deploy.cli import main

sys.exit(main())
