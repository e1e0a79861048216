"""Lane-segmentation networks (UNet, DSUNet): registry, loss, training, metrics, checkpoints, ONNX."""
