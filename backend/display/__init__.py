"""The patient display: a short-lived signed token for one session's display page."""
