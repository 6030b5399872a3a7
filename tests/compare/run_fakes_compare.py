"""``autobiopsy compare`` with the test fakes installed (for the tests that need a real
process to kill): ``python -m tests.compare.run_fakes_compare ARGS...``.

The fakes are installed at import, outside the ``__main__`` guard, so that the worker
processes of ``--workers K`` (``spawn`` imports this module in each of them) have them too.
"""

from __future__ import annotations

import sys

from autobiopsy import components
from autobiopsy.compare.command import compare
from tests import fakes

components._default = components.Registry(plugins=[fakes])

if __name__ == "__main__":
    sys.exit(compare.main(sys.argv[1:], prog_name="autobiopsy compare"))
