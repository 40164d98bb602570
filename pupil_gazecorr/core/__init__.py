"""Foundations every area builds on: errors, files, geometry, cameras, the nominal device,
wearer offsets and the dataset format. Nothing here imports any other area."""
