// The parallel-jaw hand as a wireframe, built from the store's gripper parameters
// (manifest `gripper`, metres) exactly as workers/shared/gripper.py `Gripper.boxes` lays it out in the
// hand frame: TCP at the origin, +z approach, +x closing; fingers' inner faces at x = ±width/2
// spanning z ∈ [−length/2, +length/2], the palm box behind them, and an approach stem behind that.
import * as THREE from 'three';

const STEM = 0.06; // drawn length of the approach stem behind the palm, m (a visual cue only)

/** [[min corner], [max corner]] boxes of the hand in its frame: −x finger, +x finger, palm. */
export function handBoxes(g, width) {
  const halfL = g.finger_length / 2, halfW = g.finger_width / 2, t = g.finger_thickness;
  const a = Math.min(width, g.max_aperture);
  const outer = g.max_aperture / 2 + t;
  const palmW = (g.palm_width ?? g.finger_width) / 2;
  return [
    [[-a / 2 - t, -halfW, -halfL], [-a / 2, halfW, halfL]],
    [[a / 2, -halfW, -halfL], [a / 2 + t, halfW, halfL]],
    [[-outer, -palmW, -halfL - g.palm_depth], [outer, palmW, -halfL]],
  ];
}

function boxEdges([lo, hi]) {
  const c = [0, 1, 2, 3, 4, 5, 6, 7].map((i) => [i & 1 ? hi[0] : lo[0], i & 2 ? hi[1] : lo[1], i & 4 ? hi[2] : lo[2]]);
  const edges = [[0, 1], [2, 3], [4, 5], [6, 7], [0, 2], [1, 3], [4, 6], [5, 7], [0, 4], [1, 5], [2, 6], [3, 7]];
  return edges.flatMap(([i, j]) => [...c[i], ...c[j]]);
}

/** A pose {position: [x,y,z], orientation: [x,y,z,w]} as a THREE.Matrix4. */
export function poseMatrix(pose) {
  const [x, y, z, w] = pose.orientation;
  return new THREE.Matrix4().compose(new THREE.Vector3(...pose.position), new THREE.Quaternion(x, y, z, w).normalize(),
    new THREE.Vector3(1, 1, 1));
}

/** Line segments of the hand (fingers, palm, stem) at opening `width`, in the hand frame. */
function handGeometry(g, width) {
  const boxes = handBoxes(g, width);
  const back = boxes[2][0][2];
  const positions = [...boxes.flatMap(boxEdges), 0, 0, back, 0, 0, back - STEM];
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute('position', new THREE.Float32BufferAttribute(positions, 3));
  return geometry;
}

/**
 * A grasp drawn as a THREE.Group: the hand at `grasp.pose` opened to `grasp.width`, and the
 * pre-grasp pose as a faint ghost with a dashed line between the two TCPs.
 */
export function graspObject(grasp, g, colour) {
  const group = new THREE.Group();
  const geometry = handGeometry(g, grasp.width ?? g.max_aperture);
  const hand = new THREE.LineSegments(geometry, new THREE.LineBasicMaterial({ color: colour }));
  hand.applyMatrix4(poseMatrix(grasp.pose));
  group.add(hand);
  if (grasp.pregrasp) {
    const ghost = new THREE.LineSegments(geometry, new THREE.LineBasicMaterial({ color: colour, transparent: true, opacity: 0.25 }));
    ghost.applyMatrix4(poseMatrix(grasp.pregrasp));
    const path = new THREE.Line(
      new THREE.BufferGeometry().setFromPoints([new THREE.Vector3(...grasp.pregrasp.position), new THREE.Vector3(...grasp.pose.position)]),
      new THREE.LineDashedMaterial({ color: colour, dashSize: 0.004, gapSize: 0.003, transparent: true, opacity: 0.6 }));
    path.computeLineDistances();
    group.add(ghost, path);
  }
  return group;
}
