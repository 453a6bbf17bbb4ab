"""``python -m viewer`` is the ``psd`` command."""

import sys

from viewer.cli import main

sys.exit(main())
