"""`python -m formca` == `formca`."""

import sys

from formca.cli import main

sys.exit(main())
