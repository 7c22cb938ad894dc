"""`python -m bench`: the same as `cullreplant bench`."""

import sys

from cullreplant.cli import main

sys.exit(main(["bench", *sys.argv[1:]]))
