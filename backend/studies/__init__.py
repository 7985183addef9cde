"""In-silico studies: a virtual clinical trial (cohort, arms, sessions per patient) run on
the existing workers (issue 16)."""
