"""Cell vision: image sources, tray rectification, leaf-area features, threshold and CNN classifiers."""
