"""Objects, placement, cameras, the format-neutral animated scene and USD export."""
