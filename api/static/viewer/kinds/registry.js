// The kinds the viewer can run and draw: one module each, registered here (the page's twin of
// api/kinds.py). A kind is an object:
//
//   name       job item kind, as GET /v1/jobs/{id} reports it ('classify', …)
//   label      its button text; path: its POST endpoint
//   params     [{name, label, type: 'int' | 'bool' | 'json', value, min, max}] → the run form
//   request(input, params)      the request body for the loaded cloud; `input` gives
//                               cloud() {points_b64 | cloud_id, viewpoint, frame_id},
//                               objectPoints() (the selected segment), grasps() (last classify)
//   fromInputs(inputs, params)  optional: form values from an opened job's item inputs
//   render(answer, view)        draws the answer: view.grasp(), view.add(), view.list(),
//                               view.legend(), view.chart() (see results.js)
//
// Prototype fits and fused plans (kinds 'prototypes', 'plan') join as one more module
// imported in kinds/index.js, drawing their parts and contributions through the same view.
const KINDS = new Map();

export function registerKind(kind) {
  KINDS.set(kind.name, kind);
}

export function kinds() {
  return [...KINDS.values()];
}

export function kindNamed(name) {
  return KINDS.get(name);
}
