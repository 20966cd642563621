"""Built-in arm files (TOML), read by `flexsym.arm.preset`."""
