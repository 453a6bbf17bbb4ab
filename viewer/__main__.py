"""``python -m viewer`` is the ``psd`` command."""

import sys

from viewer.commands.main import main

sys.exit(main())
