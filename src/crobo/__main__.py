import sys

from crobo.cli import main

sys.exit(main())
