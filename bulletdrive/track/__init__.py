"""Tracks: centerline geometry with lanes, the procedural generator, presets, meshing and track.json I/O."""
