"""The bench: HIL harness, in-process reference, linear theory, metrics, reports, figures."""
