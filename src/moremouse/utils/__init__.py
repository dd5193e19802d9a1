"""Small shared helpers: asset lookup, atomic file writes, cache directories."""
