"""``autobiopsy compare``: the same attempts under several profiles, summarised like the
paper's Table I.

- :mod:`.plan`: the attempts (attempt *i* runs with seed *i* under every profile, and with
  ``--phantoms M`` on the randomised phantom ``i mod M``), their folders
  ``DIR/attempts/<profile>/<i>/`` and which of them are already done (resumable).
- :mod:`.attempt`: one attempt, run by the engine in the calling process; its outcome is
  written last (``attempt.json``), so a killed attempt is redone.
- :mod:`.executors`: in this process, in a pool of worker processes, or as Ray tasks.
- :mod:`.summary`: ``summary.json``, ``table.md`` and ``attempts.csv`` from the run folders'
  ``report.json``.
- :mod:`.figures`, :mod:`.html`: the box plot, the force plot and ``compare.html``.
- :mod:`.command`: the command line.

Importing this package imports only the standard library.
"""

from __future__ import annotations

from autobiopsy.compare.plan import AttemptSpec, CompareOptions, plan_attempts

__all__ = ["AttemptSpec", "CompareOptions", "plan_attempts"]
