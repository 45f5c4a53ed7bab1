import sys

from flutter_controller.cli.main import main

sys.exit(main())
