"""``python -m eval.cli``: the same as ``birodiff``."""

import sys

from eval.cli import main

sys.exit(main())
