// POST /v1/shapes/retrieve ([Bohg16] §IV-D): per grasp, the store objects whose local shape
// matched, each mesh placed by its transform as a translucent overlay (opacity by leaf weight,
// colour by category), and the category distribution as a bar chart.
import { registerKind } from './registry.js';

const MAX_MESHES = 12; // heaviest exemplars drawn per selected grasp: more is clutter, not information

registerKind({
  name: 'retrieve',
  label: 'Retrieve',
  path: '/v1/shapes/retrieve',
  params: [
    { name: 'top_k', label: 'top_k (classified grasps)', type: 'int', value: 3, min: 1, max: 1000 },
    { name: 'max_candidates', label: 'max_candidates', type: 'int', value: 200, min: 1, max: 5000 },
    { name: 'positive_only', label: 'positive_only', type: 'bool', value: false },
    { name: 'sample_points', label: 'sample_points', type: 'int', value: 0, min: 0, max: 100000 },
  ],
  // With a classify answer loaded, retrieve for its top_k grasps; else the service picks its top one.
  request(input, p) {
    const grasps = input.grasps().slice(0, p.top_k).map((g) => g.pose);
    return {
      cloud: input.cloud(), positive_only: p.positive_only, max_candidates: p.max_candidates,
      sample_points: p.sample_points, ...(grasps.length ? { grasps } : {}),
    };
  },
  fromInputs(inputs) {
    return { positive_only: inputs.positive_only, max_candidates: inputs.max_candidates, sample_points: inputs.sample_points };
  },
  render(answer, view) {
    const results = answer.results;
    view.graspList('Retrieved for each grasp', results.map((r) => r.grasp), (g, i) =>
      `#${i + 1}  p = ${g.score.toFixed(3)}  ${results[i].n_exemplars} exemplars`);
    results.forEach((r, i) => {
      if (r.points.length) view.points(r.points, '#7f7f7f', 'shape-sample', i);
    });
    view.onSelect = (i) => {
      const r = results[i];
      view.removeKind('exemplar');
      view.chart(`Categories of grasp #${i + 1}`, Object.entries(r.categories).sort((a, b) => b[1] - a[1]));
      const top = r.exemplars.slice(0, MAX_MESHES);
      const heaviest = Math.max(...top.map((e) => e.weight), 1e-9);
      top.forEach((e) => view.mesh(`/v1/store/objects/${encodeURIComponent(e.object_id)}/mesh`, e.transform,
        view.categoryColour(e.category), 0.08 + 0.5 * (e.weight / heaviest), 'exemplar', i));
    };
  },
});
