"""``python -m naoteleop.cli``: the same as the ``naoteleop`` command."""

import sys

from naoteleop.cli import main

sys.exit(main())
