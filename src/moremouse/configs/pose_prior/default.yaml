# Synthetic behaviour pose sequences (stand-in for markerless_mouse_1 motion).
name: synthetic
seed: 0
fps: 100
arena_mm: 400.0
