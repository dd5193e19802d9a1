"""Console entry points (Hydra mains). Each finds the packaged config tree ``moremouse.configs``."""
