# No crop embeddings: the features carry keypoints only, and results have no crop floor.
