"""HTTP layer: parse, call a service, shape the answer. No SQL, no physics."""
