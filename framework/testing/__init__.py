"""The conformance kit: checks a plugin author runs from their own tests, sample inputs, and
a pytest fixture with an isolated plugin manager (``autobiopsy.testing.fixtures``)."""

from autobiopsy.testing.conformance import ConformanceError, check_component, iter_checks

__all__ = ["ConformanceError", "check_component", "iter_checks"]
