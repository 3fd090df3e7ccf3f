import sys

from savo.cli.main import main

sys.exit(main())
