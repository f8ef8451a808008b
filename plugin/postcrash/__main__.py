import sys

from postcrash.cli import main

sys.exit(main())
