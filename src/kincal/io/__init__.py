"""Edges to other tools: motion-capture exports and static-pose extraction."""
