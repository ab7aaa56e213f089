"""The reasoning service: a FastAPI HTTP API over the knowledge backends."""
