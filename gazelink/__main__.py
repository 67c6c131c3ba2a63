import sys

from gazelink.cli import main

sys.exit(main())
