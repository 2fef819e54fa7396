"""The bag tests (a package, so test/bag/conftest.py imports as bag.conftest beside test/conftest.py)."""
