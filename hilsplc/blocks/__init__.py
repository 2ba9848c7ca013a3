"""Built-in blocks of the paper's HILS model, registered through the ``hilsplc`` entry points."""
