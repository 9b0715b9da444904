"""Video-object datasets (readers, the built-in synthetic data, pre-training data) and object tracks."""
