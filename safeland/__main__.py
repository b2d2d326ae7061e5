import sys

from safeland.cli import main

sys.exit(main())
