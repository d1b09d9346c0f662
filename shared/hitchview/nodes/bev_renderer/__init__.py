"""The bev-renderer: every camera's image and the fused orientation in, the bird's-eye view out."""
