"""``python -m vdinv ...``: the ``vdinv`` command (:func:`vdinv.cli.main`), for environments
whose scripts folder is not on the PATH."""

import sys

from vdinv.cli import main

if __name__ == "__main__":  # a spawned worker process imports this module as __mp_main__: not again
    sys.exit(main())
