"""Floor 5: the applications built on the library: ``rgbaz info`` (info), ``rgbaz bench`` (bench) and
``make demo`` (demo)."""
