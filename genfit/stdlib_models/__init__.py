"""Standard models, written in the language itself (*.gm)."""
