"""Pydantic v2 request and response models. Field names carry their unit."""
