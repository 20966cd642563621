"""`python -m flexsym.cli ...`: the command line without the installed `flexsym` script."""

import sys

from flexsym.cli import main

sys.exit(main())
