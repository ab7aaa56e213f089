import sys

from surgkb.cli import main

sys.exit(main())
