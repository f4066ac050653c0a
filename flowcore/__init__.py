"""flowcore: self-supervised scene flow on lidar grid maps and camera images.

The method of Wirges, Graeter, Zhang and Stiller, "Self-Supervised Flow Estimation using
Geometric Regularization with Applications to Camera Image and Grid Map Sequences".
This package never imports web frameworks (fastapi, starlette, uvicorn, viser); `app/`
builds on it. Frames, axes and units are stated once in :mod:`flowcore.conventions`.
"""

__version__ = "0.1.0"
