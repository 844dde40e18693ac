// An adobe wall, 2 m long (x), 1.5 m high (y), 0.3 m thick (z), its base at y = 0 (Gmsh
// OpenCASCADE CSG). The scene's coarse size gives a mesh near the paper's 338 nodes and
// 1,109 elements.
SetFactory("OpenCASCADE");
Box(1) = {-1.0, 0, -0.15, 2.0, 1.5, 0.3};
