"""The camera and sensor models applied after rendering; labels never change with them.

* :mod:`~hwangmod.sensor.effects` — lens and sensor effects on the RGB (vignetting, chromatic aberration,
  motion blur, noise, JPEG), seeded per image;
* :mod:`~hwangmod.sensor.depth_noise` — a structured-light depth sensor's errors on the depth map (mm).
"""
