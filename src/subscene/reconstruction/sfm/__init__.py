"""Structure from motion with pycolmap: settings, features, the shared database, mapping."""
