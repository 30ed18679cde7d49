"""Scene loaders and result writers: the only place where raypath reads or writes files.

:mod:`raypath.simulator.io.scenes` resolves and loads scenes (files, shipped names,
``sionna:NAME``); the other modules read or write one kind of file each.
"""
