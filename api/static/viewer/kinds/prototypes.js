// POST /v1/prototypes/fit ([Detry13]): each fit's grasp as the hand coloured by fit score, the fitted
// prototype's part (GET /v1/prototypes, part frame) placed by `fitted_pose` in the grasp's colour,
// listed with prototype id, preshape and score.
import * as THREE from 'three';
import { poseMatrix } from '../gripper.js';
import { registerKind } from './registry.js';

let dictionary = null; // Promise<Map prototype id → part points [[x,y,z], …]>: one GET per page

function partPoints(api) {
  dictionary ??= api.json('/v1/prototypes').then((d) => new Map(d.prototypes.map((p) => [p.id, p.points])));
  dictionary.catch(() => { dictionary = null; }); // a failed fetch is retried by the next answer
  return dictionary;
}

/** `points` [[x,y,z], …] in the part frame → Float32Array (3n) in the cloud's frame by `pose`. */
function placed(points, pose) {
  const m = poseMatrix(pose), v = new THREE.Vector3(), out = new Float32Array(3 * points.length);
  points.forEach((p, i) => v.set(...p).applyMatrix4(m).toArray(out, 3 * i));
  return out;
}

registerKind({
  name: 'prototypes',
  label: 'Prototypes',
  path: '/v1/prototypes/fit',
  params: [
    { name: 'top_k', label: 'top_k', type: 'int', value: 5, min: 1, max: 100 },
    { name: 'workspace', label: 'workspace: {min, max} or null', type: 'json', value: 'null' },
  ],
  request(input, p) {
    return { cloud: input.cloud(), top_k: p.top_k, workspace: p.workspace };
  },
  fromInputs(inputs) {
    return { top_k: inputs.top_k, workspace: JSON.stringify(inputs.workspace) };
  },
  render(answer, view) {
    const fits = answer.fits;
    const colours = view.graspList('Prototype fits (best first)', fits.map((f) => f.grasp), (g, i) =>
      `#${i + 1}  ${fits[i].prototype_id} · ${fits[i].preshape}  s = ${fits[i].score.toFixed(3)}`);
    view.items.forEach((item, i) => { item.json = fits[i]; }); // the whole fit is what one copies
    if (!fits.length) return;
    view.later(partPoints(view.api), (parts) => fits.forEach((f, i) => {
      const points = parts.get(f.prototype_id);
      if (!points) throw new Error(`prototype ${f.prototype_id} is not in GET /v1/prototypes (the store changed?)`);
      view.points(placed(points, f.fitted_pose), colours[i], 'part', i, 'enlarged');
    }));
  },
});
