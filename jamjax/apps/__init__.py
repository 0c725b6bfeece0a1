"""Applications: the command line (``cli``) and sweeps (``sweep``); the only modules that read
argv or the environment."""
