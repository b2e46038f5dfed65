"""docsite."""
