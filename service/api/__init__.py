"""HTTP layer: dependencies, the problem handler and the route modules."""
