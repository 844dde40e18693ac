// A 0.3 x 0.04 x 0.04 m bar (x along the bar, y up, centred at the origin) with a V notch cut
// into the top face at mid-length: 6 mm wide at the top, 15 mm deep, through the whole depth
// in z. Meshed with {"geo": "notched_bar.geo", "size": h}: h (gmsh -clmax) is the element size
// everywhere; it is deliberately uniform, since the separation forces a node sees scale with
// the area of its elements, so a finer mesh at the notch would make the notch *harder* to
// break than the coarse rest.
SetFactory("OpenCASCADE");

L = 0.3;  H = 0.04;  W = 0.04;   // bar length, height, depth, metres
nw = 0.006;  nd = 0.015;         // notch width at the top face and depth, metres
over = 0.01;                     // the cutter overhangs the bar so no sliver faces are left

Box(1) = {-L/2, -H/2, -W/2, L, H, W};

// The cutter: a triangular prism, apex down at the notch tip, extruded through the bar in z.
Point(101) = {-nw/2 * (nd + over) / nd, H/2 + over, -W/2 - over};
Point(102) = { nw/2 * (nd + over) / nd, H/2 + over, -W/2 - over};
Point(103) = {0, H/2 - nd, -W/2 - over};
Line(101) = {101, 102};
Line(102) = {102, 103};
Line(103) = {103, 101};
Curve Loop(101) = {101, 102, 103};
Plane Surface(101) = {101};
cutter[] = Extrude {0, 0, W + 2 * over} { Surface{101}; };

BooleanDifference(3) = { Volume{1}; Delete; }{ Volume{cutter[1]}; Delete; };
