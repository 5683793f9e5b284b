// POST /v1/affordance ([Veres20]): the success probability of a top-down suction grasp at every
// object point as a colour map, the estimated centre of mass with its 2σ ellipsoid, the earlier
// attempts as markers (green held, red dropped) and the next-best attempt highlighted.
import * as THREE from 'three';
import { registerKind } from './registry.js';

const SIGMAS = 2; // ellipsoid radii in standard deviations
const MIN_RADIUS = 0.001; // m: a (near) degenerate covariance still shows as a dot
const XRAY = { depthTest: false, transparent: true }; // the centre of mass lies inside the object: drawn through it

/** Eigen-decomposition of a symmetric 3×3 matrix (cyclic Jacobi): {values: [3], vectors: columns}. */
export function symmetricEigen(m) {
  const a = m.map((row) => row.slice());
  const v = [[1, 0, 0], [0, 1, 0], [0, 0, 1]];
  for (let sweep = 0; sweep < 50; sweep++) {
    const off = Math.abs(a[0][1]) + Math.abs(a[0][2]) + Math.abs(a[1][2]);
    if (off < 1e-30) break;
    for (const [p, q] of [[0, 1], [0, 2], [1, 2]]) {
      if (Math.abs(a[p][q]) < 1e-300) continue;
      const theta = (a[q][q] - a[p][p]) / (2 * a[p][q]);
      const t = Math.sign(theta || 1) / (Math.abs(theta) + Math.sqrt(theta * theta + 1));
      const c = 1 / Math.sqrt(t * t + 1), s = t * c;
      for (let k = 0; k < 3; k++) { // A ← A·J, V ← V·J
        const akp = a[k][p], akq = a[k][q];
        a[k][p] = c * akp - s * akq; a[k][q] = s * akp + c * akq;
        const vkp = v[k][p], vkq = v[k][q];
        v[k][p] = c * vkp - s * vkq; v[k][q] = s * vkp + c * vkq;
      }
      for (let k = 0; k < 3; k++) { // A ← Jᵀ·A
        const apk = a[p][k], aqk = a[q][k];
        a[p][k] = c * apk - s * aqk; a[q][k] = s * apk + c * aqk;
      }
    }
  }
  return { values: [a[0][0], a[1][1], a[2][2]], vectors: v };
}

function ellipsoid(com) {
  const { values, vectors } = symmetricEigen(com.covariance);
  const radii = values.map((l) => Math.max(SIGMAS * Math.sqrt(Math.max(l, 0)), MIN_RADIUS));
  const mesh = new THREE.Mesh(new THREE.SphereGeometry(1, 24, 16),
    new THREE.MeshStandardMaterial({ color: '#e377c2', opacity: 0.35, depthWrite: false, ...XRAY }));
  const basis = new THREE.Matrix4().set(
    vectors[0][0] * radii[0], vectors[0][1] * radii[1], vectors[0][2] * radii[2], com.position[0],
    vectors[1][0] * radii[0], vectors[1][1] * radii[1], vectors[1][2] * radii[2], com.position[1],
    vectors[2][0] * radii[0], vectors[2][1] * radii[1], vectors[2][2] * radii[2], com.position[2],
    0, 0, 0, 1);
  mesh.applyMatrix4(basis);
  return mesh;
}

function ball(position, radius, colour, material = {}) {
  const mesh = new THREE.Mesh(new THREE.SphereGeometry(radius, 16, 12), new THREE.MeshStandardMaterial({ color: colour, ...material }));
  mesh.position.set(...position);
  return mesh;
}

registerKind({
  name: 'affordance',
  label: 'Affordance',
  path: '/v1/affordance',
  params: [
    { name: 'cluster', label: 'object (segment #)', type: 'int', value: 1, min: 1, max: 1000 },
    { name: 'history', label: 'history: [{position, force, torque, success}]', type: 'json', value: '[]' },
  ],
  request(input, p) {
    return { object: input.objectPoints(p.cluster), history: p.history };
  },
  fromInputs(inputs) {
    return { history: JSON.stringify(inputs.history, null, 1) };
  },
  render(answer, view, inputs) {
    view.points(inputs.object_points, answer.probabilities, 'affordance', null, 'enlarged');
    view.legend('p(suction grasp holds)', 0, 1);
    view.dimCloud();
    const items = [];
    const mass = answer.mass;
    view.add(ball(answer.com.position, 0.004, '#e377c2', XRAY), 'com', items.length);
    view.add(ellipsoid(answer.com), 'com', items.length);
    items.push({ label: `centre of mass  ${answer.com.position.map((x) => x.toFixed(3)).join(', ')} m  `
      + `(${(mass.value * 1000).toFixed(0)} ± ${(mass.std * 1000).toFixed(0)} g)`, colour: '#e377c2', json: answer.com });
    const next = ball(answer.next_best, 0.005, '#ffbf00');
    next.add(new THREE.ArrowHelper(new THREE.Vector3(0, 0, -1), new THREE.Vector3(0, 0, 0.06), 0.055, '#ff8c00', 0.015, 0.008));
    view.add(next, 'next-best', items.length);
    items.push({ label: `next best  ${answer.next_best.map((x) => x.toFixed(3)).join(', ')} m`, colour: '#ffbf00',
      json: { next_best: answer.next_best } });
    inputs.history.forEach((a) => {
      view.add(ball(a.position, 0.003, a.success ? '#2ca02c' : '#d62728'), 'attempt', items.length);
      items.push({ label: `attempt ${a.success ? 'held' : 'dropped'}  |F| = ${Math.hypot(...a.force).toFixed(2)} N`,
        colour: a.success ? '#2ca02c' : '#d62728', json: a });
    });
    view.list('Affordance', items);
  },
});
