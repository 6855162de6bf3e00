"""Reading and writing meshes, animations and markers (placeholder, see dispatch)."""
