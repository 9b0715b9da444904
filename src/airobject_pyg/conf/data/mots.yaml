# MOTSChallenge / KITTI-MOTS layout (images/<seq>/*.jpg, instances/<seq>/*.png: 16-bit class*1000+id, 10000 =
# ignore). The default root is ../shared/data/mots_0005: one street video, 103 pedestrians that look alike, 7.8 per
# frame, leaving and coming back. For KITTI-MOTS or the full MOTSChallenge, set data.root=<dir> and, for a
# selection, data.splits.test.videos=[0002,0005].
name: mots
root: ${paths.shared_data}/mots_0005
splits:
  test:
    _target_: airobject_pyg.data.mots.MotsDataset
    root: ${data.root}
    videos: null
