"""``python -m vdinv ...``: the ``vdinv`` command (:func:`vdinv.cli.main`), for environments
whose scripts folder is not on the PATH."""

import sys

from vdinv.cli import main

if __name__ == "__main__":  # the command runs only as ``-m``, not when a tool imports this module
    sys.exit(main())
