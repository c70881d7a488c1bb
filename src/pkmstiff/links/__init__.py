"""Link stiffness models: sections, beams (more in later versions)."""
