"""The report's method, one pure module per step: numpy arrays and small dataclasses in and out.

sampling      step 1  virtual point cloud from the design meshes
coarse        step 2  absolute orientation from control point pairs (Horn)
matching      step 3  nearest-neighbour matching within the threshold
icp           step 4  point-to-point ICP (fine registration)
segmentation  step 5  per-element fragments, denoising
completion    step 6  top slice, clustering, convex hull, equation 4-1
rules         step 7  monotone, precedence and not-detected rules across dates
planning      step 8  as-planned POC and differences
spr811        steps 2-6 for one scan date, composed as in the report
neighbours    the KD-tree every step queries (pykdtree, Morton-ordered queries, exact ICP correspondence tracking)
"""
