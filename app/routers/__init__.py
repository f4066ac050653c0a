"""One router per resource of the REST contract (DESIGN.md)."""
