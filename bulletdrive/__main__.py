import sys

from bulletdrive.cli import main

sys.exit(main())
