"""CPU rendering of the body model: depth buffer, visibility, silhouettes, contour vertices, shaded images.

- `raster.rasterize`: the fast numba z-buffer rasterizer; `raster_reference.rasterize` the slow one it is
  tested against.
- `visibility`: visible vertices, silhouette mask, contour (outline) vertices with outward normals.
- `shade`: textured Lambert shading, supersampling box filter, vertex normals (synthetic takes).
"""
