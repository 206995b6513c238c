"""Projections of the episodes: the dataset index (transition tables + frame cache) and the
torch loaders over it.

    vpa.data.index     DatasetIndex: DATASET/index/ (parquet tables + frame cache), read side
    vpa.data.build     build_index: `vpa build`, incremental and atomic, write side
    vpa.data.config    BuildConfig: the split seed and fraction (`vpa build --set`)
    vpa.data.frames    the frame cache
    vpa.data.fields    the tables' columns
    vpa.data.loaders   torch datasets and a batch loader over the index (imports torch)

Data comes in through :mod:`vpa.ingest` and leaves through :mod:`vpa.export`. Importing this
package imports neither torch nor rosbags; import the module you need.
"""
