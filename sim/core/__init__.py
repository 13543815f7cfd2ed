"""The shared vocabulary of every stage: poses, rectangles, fields, the camera model, captures,
the class table and file I/O helpers. Pure and dependency-light: it imports nothing else of the
project, and everything else may import it."""
