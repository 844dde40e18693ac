// A hemispherical bowl: outer radius 6 cm, wall 1 cm, open at the top (y = 0) (Gmsh
// OpenCASCADE CSG). Metres; the mesh size comes from the scene.
SetFactory("OpenCASCADE");
R = 0.06;  // outer radius
t = 0.01;  // wall thickness
Sphere(1) = {0, 0, 0, R};
Sphere(2) = {0, 0, 0, R - t};
Box(3) = {-2 * R, 0, -2 * R, 4 * R, 2 * R, 4 * R};  // the upper half goes
BooleanDifference{ Volume{1}; Delete; }{ Volume{2, 3}; Delete; }
