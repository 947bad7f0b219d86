"""``python -m knee_ctl``: the ``knee-ctl`` command line."""

import sys

from knee_ctl.cli.main import main

sys.exit(main())
