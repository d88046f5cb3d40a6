"""``python -m conclave_cli``: the same as the ``conclave`` console script."""

import sys

from conclave_cli import main

sys.exit(main())
