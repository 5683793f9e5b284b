// POST /v1/grasps/classify: ranked parallel-jaw grasps, each drawn as the hand coloured by score.
import { registerKind } from './registry.js';

registerKind({
  name: 'classify',
  label: 'Classify',
  path: '/v1/grasps/classify',
  params: [
    { name: 'top_k', label: 'top_k', type: 'int', value: 10, min: 1, max: 16000 },
    { name: 'max_candidates', label: 'max_candidates', type: 'int', value: 200, min: 1, max: 5000 },
  ],
  request(input, p) {
    return { cloud: input.cloud(), top_k: p.top_k, max_candidates: p.max_candidates };
  },
  fromInputs(inputs) {
    return { top_k: inputs.top_k, max_candidates: inputs.max_candidates };
  },
  render(answer, view) {
    view.graspList('Grasps (best first)', answer.grasps, (g, i) => `#${i + 1}  p = ${g.score.toFixed(3)}  `
      + `w = ${(g.width * 1000).toFixed(0)} mm`);
  },
});
