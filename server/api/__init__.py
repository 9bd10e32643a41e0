"""HTTP layer: pydantic schemas and one router per resource."""
