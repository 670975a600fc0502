// The skeleton helper (forward kinematics, T-pose-relative rotations by humanoid bone name) is
// the one the viewer page uses; it needs no package. See docs/wire-format.md "T-pose rest".
export * from "../../../wiimocapd/viewer/static/skeleton.mjs";
