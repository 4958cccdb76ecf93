"""Image cues per camera and frame: silhouettes (chroma key, background subtraction, take masks),
silhouette borders with outward normals and O(1) nearest-border lookup, and KLT optical flow."""
