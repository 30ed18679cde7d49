"""Independent references shared by tests/ and validation/: closed forms, image-method
and mode-sum references, independent geometry checks, scene builders and a server harness.

Not part of the installed package; both tests/ and validation/ import it from the
repository root.
"""
