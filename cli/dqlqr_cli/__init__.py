"""The dqlqr command line."""
