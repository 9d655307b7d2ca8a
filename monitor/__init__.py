"""pSTL specifications and their online robustness monitor."""
