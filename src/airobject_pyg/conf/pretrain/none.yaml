# No self-supervised pre-training: stage 1 starts from random weights (the package's first-wave recipe).
