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
//   render(answer, view)        draws the answer: view.graspList(), view.add(), view.points(),
//                               view.mesh(), view.list(), view.legend(), view.chart(),
//                               view.later() for what loads asynchronously (see results.js);
//                               an answer's `reason` is shown under the list by the page
//
// A new kind is one more module imported in kinds/index.js.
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
