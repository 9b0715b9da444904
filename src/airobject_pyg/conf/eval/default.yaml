# The paper's protocol (docs/METHOD.md 3): query = first half of an object's valid frames, reference = second half.
# within_video: negatives are the other objects of the same video (the paper); cross_video: every object of the set.
negatives: within_video
# Frames per descriptor: null = one descriptor per half; a list runs the sequence-length ablation (paper Table 3),
# e.g. [1, 2, 4, 8, 16, null].
seq_len: null
# Score each part of a split read as a VideoUnion alone too (`<method> @<part>`), e.g. data=real_mix split=val: its
# DAVIS objects, COCO views and pedestrians.
by_part: false
# The local feature matching baseline (mutual nearest neighbours, inlier ratio as the score).
local_matching: false
batch_size: 32
