#pragma once
// Rays against the scene's objects (boxes, cylinders and the other shapes of gen::Object), in
// each object's local frame: the camera renderer and the lidar trace through these.
#include <Eigen/Dense>

#include "host/data/gen/scene.h"

namespace vkdba::data::gen {

// Object-local <-> world directions and points.
Eigen::Vector3d to_local(const Object& o, const Eigen::Vector3d& v);
Eigen::Vector3d from_local(const Object& o, const Eigen::Vector3d& v);
// The nearest hit of the ray O + t D with t in (tmin, tmax): t, the face hit and the local point.
bool intersect(const Object& o, const Eigen::Vector3d& O, const Eigen::Vector3d& D, double tmin, double tmax, double& t,
               int& face, Eigen::Vector3d& local);
// The world normal of a hit (face, local point).
Eigen::Vector3d normal_of(const Object& o, int face, const Eigen::Vector3d& local);
// The 8 corners of the object's bounding box, in the world.
void corners(const Object& o, Eigen::Vector3d out[8]);

}  // namespace vkdba::data::gen
