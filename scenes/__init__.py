"""Example scenes shipped with raypath as package data (YAML scenes, meshes, pattern tables)."""
