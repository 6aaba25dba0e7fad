"""The book: figures, tables, the reproduction report, the build and its checks."""
