"""Application-wide building blocks: settings, database, problem types, metrics."""
