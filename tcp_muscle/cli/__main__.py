"""``python -m tcp_muscle.cli``: the same as the ``tcp-muscle`` command."""

import sys

from .main import main

sys.exit(main())
