"""Other projects' plants and conventions, converted to this toolchain's (issue 19)."""
