"""Built-in arm files (TOML), read by `flexsym.files.armfile.preset`."""
