import sys

from exoapp.cli import main

sys.exit(main())
