"""Training the learned abstractions: config, data, loop, export and CLI commands."""
