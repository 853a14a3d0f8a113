"""Flow6D: category-level 6D pose (and articulation) estimation from a depth point cloud."""
