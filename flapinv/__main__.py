"""``python -m flapinv`` runs the ``flapinv`` command."""

import sys

from flapinv.cli.main import main

sys.exit(main())
