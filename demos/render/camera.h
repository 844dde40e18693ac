#pragma once
/// \file camera.h
/// A pinhole camera: where it is, what it looks at, and the matrices and pixel projection
/// the renderer uses. Also the automatic framing of a snapshot.

#include <string>

#include <Eigen/Core>

#include "render/snapshot.h"

namespace bf::render {

/// A perspective camera. The image's vertical field of view is fovDeg; the horizontal one
/// follows from the image's aspect ratio.
struct Camera {
  Eigen::Vector3d eye{0.0, 0.0, 5.0};     ///< camera position, world, metres
  Eigen::Vector3d target{0.0, 0.0, 0.0};  ///< point at the image centre, world, metres
  Eigen::Vector3d up{0.0, 1.0, 0.0};      ///< world direction that appears upwards (any length)
  double fovDeg = 40.0;                   ///< vertical field of view, degrees, in (0, 180)
};

/// Throws bf::Error naming `key` ("output.camera.up: ...") if the camera is unusable: a
/// non-finite value, eye equal to target, up zero or parallel to the viewing direction, or a
/// field of view outside (0, 180) degrees.
void validateCamera(const Camera& c, const std::string& key);

/// The framing used when a scene gives no camera: looks at the centre of the snapshot's
/// bounds, grown by their footprint on the ground plane (so a falling body stays in view down
/// to the ground), from 30 degrees around and 25 degrees above the bounds, with "up" the
/// ground normal (world y without a ground). The distance makes the bounds' enclosing sphere
/// fill the narrower field of view of a width/height = `aspect` image. Vertical field of view
/// 40 degrees. An empty snapshot gets a unit-size view of the origin.
Camera autoCamera(const Snapshot& s, double aspect);

/// World-to-eye (view) matrix of OpenGL's convention: the camera looks down its -z axis, x to
/// the right, y up.
Eigen::Matrix4d viewMatrix(const Camera& c);

/// OpenGL perspective projection for the camera's field of view, `aspect` = width / height
/// and clip distances near < far (metres, both > 0).
Eigen::Matrix4d projectionMatrix(const Camera& c, double aspect, double near, double far);

/// Where world point `p` lands in a width x height image, in pixels: x to the right from the
/// left edge, y down from the top edge (pixel (i, j) covers [i, i+1) x [j, j+1)). z of the
/// result is the distance of p in front of the camera, metres (negative: behind it).
Eigen::Vector3d projectToPixel(const Camera& c, int width, int height, const Eigen::Vector3d& p);

}  // namespace bf::render
