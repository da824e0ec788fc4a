"""``python -m dbnoil`` runs the command line."""

import sys

from dbnoil.cli import main

sys.exit(main())
