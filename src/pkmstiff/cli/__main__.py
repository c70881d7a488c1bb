"""``python -m pkmstiff.cli ARGS``: the ``pkmstiff`` command."""

import sys

from . import main

sys.exit(main())
