"""``python -m vdinv ...``: the ``vdinv`` command (:func:`vdinv.cli.main`), for environments
whose scripts folder is not on the PATH."""

import sys

from vdinv.cli import main

sys.exit(main())
