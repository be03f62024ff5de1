"""SfM of a subscene (pycolmap), CPU stereo densification and the scale to millimetres."""
