"""Floor 0: the data model, the one exception tree, formats, limits, thread pools and the camera;
every floor above may use them."""
