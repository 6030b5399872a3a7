"""``autobiopsy compare`` with the test fakes installed (for the tests that need a real
process to kill): ``python -m tests.compare.run_fakes_compare ARGS...``."""

from __future__ import annotations

import sys

from autobiopsy import components
from autobiopsy.compare.command import compare
from tests import fakes

if __name__ == "__main__":
    components._default = components.Registry(plugins=[fakes])
    sys.exit(compare.main(sys.argv[1:], prog_name="autobiopsy compare"))
