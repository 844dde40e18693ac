// A round terra-cotta flower tray (a saucer): 24 cm across, 3 cm high, walls and floor 8 mm
// thick (Gmsh OpenCASCADE CSG). Metres; the mesh size comes from the scene. The floor's
// underside is at y = 0.
SetFactory("OpenCASCADE");
R = 0.12;   // outer radius
H = 0.03;   // height
t = 0.008;  // wall and floor thickness
Cylinder(1) = {0, 0, 0, 0, H, 0, R};
Cylinder(2) = {0, t, 0, 0, H, 0, R - t};
BooleanDifference{ Volume{1}; Delete; }{ Volume{2}; Delete; }
