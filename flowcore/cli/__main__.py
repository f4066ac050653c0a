"""``python -m flowcore.cli`` (and ``torchrun -m flowcore.cli train ...``)."""

import sys

from flowcore.cli import main

sys.exit(main())
