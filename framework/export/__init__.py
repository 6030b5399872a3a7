"""Files for 3D Slicer: the compounded US volume as NRRD (:mod:`.nrrd`) and lesion centroids as
a markups point list (:mod:`.slicer`); both use the base-frame mapping of :mod:`.space`."""
