# NeRF stage only (no explicit-mesh stage).
enabled: false
