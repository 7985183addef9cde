"""Test-only station kinds, loaded as plugins (``REHAB_STATION_PLUGINS=tests.plugins.toy_kind``)."""
