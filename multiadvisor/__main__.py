"""``python -m multiadvisor COMMAND ...``: the ``multiadvisor`` console script, for an
environment whose scripts folder is not on the PATH."""

import sys

from multiadvisor.cli import main

sys.exit(main())
