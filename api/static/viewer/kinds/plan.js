// POST /v1/grasps/plan ([Brook11]): every fused grasp as the hand coloured by score, its
// per-representation contributions C(r|o)·C(s|g,r) as a stacked bar (and numbers) in the list, the
// representation confidences C(r|o) charted in the same colours, and the top recognition
// hypotheses' store meshes as translucent overlays placed by their poses (opacity by probability).
import { poseMatrix } from '../gripper.js';
import { labelColour } from '../colours.js';
import { registerKind } from './registry.js';

const MAX_HYPOTHESES = 3; // meshes drawn: the rest are unlikely and clutter the object
const BAR_PX = 150; // width of a confidence of 1 in the contribution bars

/** The list label of fused grasp `g`: its score, then its contributions as a bar and as numbers. */
function label(g, i, view) {
  const node = document.createElement('span');
  node.append(`#${i + 1}  p = ${g.score.toFixed(3)}  w = ${(g.width * 1000).toFixed(0)} mm`);
  const bar = document.createElement('span');
  bar.className = 'contributions';
  const values = document.createElement('span');
  values.className = 'contribution-values';
  const shares = Object.entries(g.contributions).filter(([, v]) => v > 0).sort((a, b) => b[1] - a[1]);
  for (const [rep, v] of shares) {
    const part = document.createElement('span');
    Object.assign(part.style, { width: `${BAR_PX * v}px`, background: `#${view.categoryColour(rep).getHexString()}` });
    part.title = `${rep}: ${v.toFixed(3)}`;
    bar.append(part);
  }
  values.textContent = shares.map(([rep, v]) => `${rep} ${v.toFixed(3)}`).join(' · ') || 'no contribution';
  node.append(bar, values);
  return node;
}

registerKind({
  name: 'plan',
  label: 'Plan',
  path: '/v1/grasps/plan',
  params: [
    { name: 'top_k', label: 'top_k', type: 'int', value: 10, min: 1, max: 100 },
    { name: 'naive', label: 'naive (top hypothesis only)', type: 'bool', value: false },
  ],
  request(input, p) {
    return { cloud: input.cloud(), top_k: p.top_k, naive: p.naive };
  },
  fromInputs(inputs) {
    return { top_k: inputs.top_k, naive: inputs.naive };
  },
  render(answer, view) {
    view.graspList('Fused grasps (best first)', answer.grasps, (g, i) => label(g, i, view));
    const confidences = Object.entries(answer.confidences).sort((a, b) => b[1] - a[1]);
    if (confidences.length) view.chart('Representation confidence C(r|o)', confidences);
    const hypotheses = answer.hypotheses.slice(0, MAX_HYPOTHESES);
    const items = hypotheses.map((h, k) => {
      const colour = labelColour(k + 1);
      view.mesh(`/v1/store/objects/${encodeURIComponent(h.object_id)}/mesh`, poseMatrix(h.pose), colour,
        0.1 + 0.4 * h.probability, 'hypothesis');
      return { label: `hypothesis ${h.object_id}  P = ${h.probability.toFixed(3)}`, colour: `#${colour.getHexString()}`, json: h };
    });
    view.list('Fused grasps (best first), then recognition hypotheses', [...view.items, ...items]);
  },
});
