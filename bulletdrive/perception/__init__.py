"""CNN-PP perception: segmentation -> lateral offset, clustering, IPM, parallel fit, curvature, Kalman."""
