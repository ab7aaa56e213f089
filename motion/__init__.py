"""Motion: Dynamic Movement Primitives, superquadric obstacles, demonstrations, Panda kinematics."""
