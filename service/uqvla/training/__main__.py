import sys

from uqvla.training.cli import main

sys.exit(main())
