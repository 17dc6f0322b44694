"""dustysph's Python side: figures of runs (``dustysph.plot``). The reader, the in-process
simulation API and the analysis functions with sarracen's names come with the Python package."""
