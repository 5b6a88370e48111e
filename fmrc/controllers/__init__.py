"""Reference and example controllers for every domain."""
