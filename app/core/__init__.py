"""Cross-cutting service infrastructure: settings, database, errors, limits."""
