"""``python -m calibkit`` = the ``calibkit`` command."""
import sys

from calibkit.workflow.cli import main

sys.exit(main())
