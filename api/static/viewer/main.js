// The viewer page: load a cloud (file upload, store view, or an existing job), run a kind on it,
// draw the answer. Every failure is shown in the API's words and leaves the scene as it was.
// `window.viewer` exposes the state to tests and to the console.
import * as THREE from 'three';
import { Api, decodeFloat32, encodeFloat32 } from './api.js';
import { labelColour, labelLegend, PALETTE, scale, scaleLegend, UNLABELLED } from './colours.js';
import { Results } from './results.js';
import { Scene } from './scene.js';
import './kinds/index.js';
import { kindNamed, kinds } from './kinds/registry.js';

const $ = (id) => document.getElementById(id);
const api = new Api();
const scene = new Scene($('stage'));
const legends = { cloud: '', result: '' };
const ui = {
  list: $('results'), title: $('results-title'), chart: $('chart'), selected: $('selected'),
  selectedJson: $('selected-json'), setLegend: (html) => { legends.result = html; drawLegend(); },
};

const state = {
  gripper: null, // the store's gripper parameters
  cloud: null, // {points: Float32Array, source: {cloud_id} | {points_b64}, frame_id, label}
  segmentation: null, // the POST /v1/scenes/segment answer, labels as Int32Array
  results: null, // the Results on screen
  shown: null, // {kind, jobId, answer, inputs}
  lastGrasps: [], // the last classify answer's grasps (what retrieve retrieves for)
  job: null, // {id, cancelled, started} while a job runs
  progress: null, // the last GET /v1/jobs/{id} polled: {state, progress: {done, total}, …}
  message: '',
};

function drawLegend() {
  const html = [legends.cloud, legends.result].filter(Boolean).join('<hr>');
  $('legend').hidden = !html;
  $('legend').innerHTML = html;
}

function showMessage(text, ok = false) {
  state.message = text;
  $('message').hidden = !text;
  $('message').textContent = text;
  $('message').classList.toggle('ok', ok);
}

function setStatus(text) {
  $('status').textContent = text;
}

/** Run `fn`; an error becomes the message, the scene stays as it was. */
async function guard(fn) {
  try {
    showMessage('');
    return await fn();
  } catch (err) {
    showMessage(err.message || String(err));
    console.error(err);
    return undefined;
  }
}

// -- the cloud ------------------------------------------------------------------------------------

function viewpoint() {
  const v = ['vp-x', 'vp-y', 'vp-z'].map((id) => parseFloat($(id).value));
  return v.every(Number.isFinite) ? v : null;
}

function setViewpoint(v) {
  ['vp-x', 'vp-y', 'vp-z'].forEach((id, i) => { $(id).value = v ? +v[i].toFixed(4) : ''; });
}

function centroid(points) {
  const c = [0, 0, 0];
  for (let i = 0; i < points.length; i++) c[i % 3] += points[i];
  return c.map((x) => (3 * x) / points.length);
}

function colourCloud() {
  const { points } = state.cloud;
  const colours = new Float32Array(points.length);
  const seg = state.segmentation;
  if ($('colour-by').value === 'segment' && seg) {
    const palette = [...Array(seg.clusters.length + 1).keys()].map(labelColour);
    const none = new THREE.Color(UNLABELLED);
    seg.labels.forEach((l, i) => (l >= 0 ? palette[l] : none).toArray(colours, 3 * i));
    legends.cloud = labelLegend('segments', [['table', PALETTE[0]],
      ...seg.clusters.map((c, k) => [`object ${k + 1} (${c.points} pts)`, `#${palette[k + 1].getHexString()}`]),
      ['neither', UNLABELLED]]);
  } else {
    const n = seg ? seg.table.normal : [0, 0, 1];
    const offset = seg ? seg.table.offset : 0;
    const h = new Float32Array(points.length / 3);
    for (let i = 0; i < h.length; i++) h[i] = n[0] * points[3 * i] + n[1] * points[3 * i + 1] + n[2] * points[3 * i + 2] + offset;
    let lo = Infinity, hi = -Infinity;
    h.forEach((x) => { lo = Math.min(lo, x); hi = Math.max(hi, x); });
    const c = new THREE.Color();
    h.forEach((x, i) => scale((x - lo) / (hi - lo || 1), c).toArray(colours, 3 * i));
    legends.cloud = scaleLegend(seg ? 'height above the table, m' : 'z, m', lo.toFixed(3), hi.toFixed(3));
  }
  scene.setCloudColours(colours);
  drawLegend();
}

/** Centroid (m) and horizontal radius about it (m) of a cloud: where and how wide the grid is. */
function cloudExtent(points) {
  let r = 0;
  const c = centroid(points);
  for (let i = 0; i < points.length; i += 3) {
    r = Math.max(r, Math.hypot(points[i] - c[0], points[i + 1] - c[1]));
  }
  return { centre: c, radius: r };
}

/** Bounding sphere (centre, radius, m) of the points labelled as objects (label ≥ 1). */
function objectsSphere(points, labels) {
  const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  labels.forEach((l, i) => {
    if (l < 1) return;
    for (let k = 0; k < 3; k++) {
      lo[k] = Math.min(lo[k], points[3 * i + k]);
      hi[k] = Math.max(hi[k], points[3 * i + k]);
    }
  });
  const centre = lo.map((x, k) => (x + hi[k]) / 2);
  return { centre, radius: Math.hypot(...hi.map((x, k) => x - lo[k])) / 2 };
}

/** Show a new cloud; the viewpoint, when known, is shown and the scene segmented from it. */
async function setCloud(points, source, label, frameId, vp) {
  if (!points.length) throw new Error(`${label}: the cloud is empty`);
  state.cloud = { points, source, label, frame_id: frameId ?? '' };
  state.segmentation = null;
  state.lastGrasps = [];
  state.results = new Results(scene, ui, state.gripper, api);
  state.shown = null;
  ui.title.textContent = 'Results';
  const { centre, radius } = cloudExtent(points);
  setViewpoint(vp);
  scene.setCloud(points, new Float32Array(points.length));
  let zmin = Infinity;
  for (let i = 2; i < points.length; i += 3) zmin = Math.min(zmin, points[i]);
  scene.setTable([0, 0, 1], -zmin, centre, Math.max(4 * radius, 0.2));
  colourCloud();
  scene.setViewpoint(viewpoint(), centre);
  scene.frame(viewpoint());
  $('cloud-info').textContent = `${label}: ${points.length / 3} points${frameId ? `, frame ${frameId}` : ''}`;
  await segment();
}

/** The planners' segmentation of the loaded cloud (table + clusters), shown as colours and the grid. */
async function segment() {
  const vp = viewpoint();
  if (!state.cloud || !vp) {
    setStatus(state.cloud ? 'set the viewpoint (sensor origin) to segment and run' : '');
    return;
  }
  setStatus('segmenting…');
  try {
    const { answer } = await api.run('/v1/scenes/segment', { cloud: cloudRequest() }, () => {});
    state.segmentation = { ...answer, labels: Int32Array.from(answer.labels) };
    const { centre, radius } = cloudExtent(state.cloud.points);
    scene.setTable(answer.table.normal, answer.table.offset, centre, Math.max(4 * radius, 0.2));
    colourCloud();
    const objects = objectsSphere(state.cloud.points, state.segmentation.labels);
    scene.frame(vp, objects.centre, objects.radius);
    setStatus(`segmented: table + ${answer.clusters.length} object(s)`);
  } catch (err) {
    state.segmentation = null;
    colourCloud();
    setStatus(`not segmented (${err.message}); coloured by height`);
  }
}

/** The loaded cloud as a request's `cloud`: its source, viewpoint and frame. */
function cloudRequest() {
  if (!state.cloud) throw new Error('load a cloud first (drop a file, open a store view or a job)');
  const vp = viewpoint();
  if (!vp) throw new Error('cloud.viewpoint: set the viewpoint (sensor origin x, y, z, m) first');
  return { ...state.cloud.source, viewpoint: vp, frame_id: state.cloud.frame_id };
}

/** The points of segment `cluster` (1 = the largest object) as an affordance `object`; all without segmentation. */
function objectPoints(cluster) {
  const { points } = state.cloud;
  const seg = state.segmentation;
  if (!seg) return { points_b64: encodeFloat32(points), frame_id: state.cloud.frame_id };
  if (cluster > seg.clusters.length) throw new Error(`object (segment #): the cloud has ${seg.clusters.length} object segment(s)`);
  const picked = new Float32Array(3 * seg.clusters[cluster - 1].points);
  let j = 0;
  seg.labels.forEach((l, i) => { if (l === cluster) { picked.set(points.subarray(3 * i, 3 * i + 3), j); j += 3; } });
  return { points_b64: encodeFloat32(picked), frame_id: state.cloud.frame_id };
}

async function loadFile(file) {
  setStatus(`uploading ${file.name}…`);
  const up = await api.upload(file);
  const back = await api.json(`/v1/clouds/${up.cloud_id}`);
  await setCloud(decodeFloat32(back.points_b64), { cloud_id: up.cloud_id }, file.name, '', viewpoint());
}

async function loadViews() {
  const page = await api.json('/v1/store/views?split=test&limit=500');
  $('views').append(...page.items.map((v) => new Option(`${v.object_id} · view ${v.view} (${v.points} pts)`, v.url)));
}

async function openView(url) {
  const v = await api.json(url);
  await setCloud(decodeFloat32(v.points_b64), { points_b64: v.points_b64 }, `${v.object_id} view ${v.view}`,
    v.frame_id, v.viewpoint);
}

// -- jobs -----------------------------------------------------------------------------------------

/** An item's inputs with every {b64, shape} array decoded (Float32Array; 1-D as a plain array). */
function decodeInputs(node) {
  if (Array.isArray(node)) return node.map(decodeInputs);
  if (node && typeof node === 'object') {
    if (typeof node.b64 === 'string' && Array.isArray(node.shape)) {
      const values = decodeFloat32(node.b64);
      return node.shape.length === 1 ? Array.from(values) : values;
    }
    return Object.fromEntries(Object.entries(node).map(([k, v]) => [k, decodeInputs(v)]));
  }
  return node;
}

function progressShown(job) {
  state.progress = job;
  $('progress-box').hidden = false;
  $('progress').max = job.progress.total;
  $('progress').value = job.progress.done;
  const seconds = ((performance.now() - state.job.started) / 1000).toFixed(0);
  $('progress-text').textContent = `${job.state} ${job.progress.done}/${job.progress.total} · ${seconds} s`;
}

async function withJob(fn) {
  state.job = { cancelled: false, started: performance.now(), id: null };
  document.querySelectorAll('#run-buttons button').forEach((b) => { b.disabled = true; });
  try {
    return await fn(state.job);
  } finally {
    state.job = null;
    $('progress-box').hidden = true;
    document.querySelectorAll('#run-buttons button').forEach((b) => { b.disabled = false; });
  }
}

function show(kind, answer, inputs, jobId) {
  state.results = new Results(scene, ui, state.gripper, api);
  state.shown = { kind: kind.name, jobId, answer, inputs };
  if (kind.name === 'classify') state.lastGrasps = answer.grasps;
  kind.render(answer, state.results, inputs);
  if (answer.reason) state.results.note(answer.reason); // an empty answer says why, for every kind
  state.results.select(0);
  history.replaceState(null, '', `/viewer?job=${jobId}`);
  $('job-id').value = jobId;
  setStatus(`${kind.label}: job ${jobId}`);
}

async function runKind(kind) {
  const body = kind.request({ cloud: cloudRequest, objectPoints, grasps: () => state.lastGrasps }, formValues(kind));
  await withJob(async (job) => {
    setStatus(`${kind.label}: running…`);
    const { jobId, answer } = await api.run(kind.path, body, (j) => { job.id = j.id; progressShown(j); }, job);
    const { inputs } = await api.json(`/v1/jobs/${jobId}/items/0/inputs`);
    show(kind, answer, decodeInputs(inputs), jobId);
  });
}

async function openJob(jobId, index = 0) {
  jobId = jobId.trim();
  if (!/^[0-9a-f]{32}$/.test(jobId)) throw new Error(`job id: ${JSON.stringify(jobId)} is not a job id (32 hex digits)`);
  await withJob(async (job) => {
    job.id = jobId;
    let record = await api.json(`/v1/jobs/${jobId}`);
    if (index >= record.kinds.length) throw new Error(`job ${jobId} has ${record.kinds.length} item(s), no item ${index}`);
    const kind = kindNamed(record.kinds[index]);
    if (!kind) throw new Error(`job ${jobId} item ${index} is a '${record.kinds[index]}' job; this viewer draws ${kinds().map((k) => k.name).join(', ')}`);
    if (record.state !== 'done') record = await api.waitJob(jobId, progressShown, job);
    const result = record.results[index];
    if (result === null) throw new Error(`job ${jobId} was cancelled before item ${index} ran`);
    if (result.error) throw new Error(`job ${jobId}: ${result.error.field ? `${result.error.field}: ` : ''}${result.error.message}`);
    const inputs = decodeInputs((await api.json(`/v1/jobs/${jobId}/items/${index}/inputs`)).inputs);
    const points = inputs.points ?? inputs.object_points;
    await setCloud(points, { points_b64: encodeFloat32(points) }, `job ${jobId.slice(0, 8)}… item ${index}`,
      inputs.frame_id, inputs.viewpoint ?? null);
    if (kind.fromInputs) setForm(kind, kind.fromInputs(inputs));
    show(kind, result, inputs, jobId);
  });
}

// -- the run form -----------------------------------------------------------------------------------

function buildForm() {
  for (const kind of kinds()) {
    const button = document.createElement('button');
    button.id = `run-${kind.name}`;
    button.textContent = kind.label;
    button.addEventListener('click', () => guard(() => runKind(kind)));
    $('run-buttons').append(button);
    const fieldset = document.createElement('fieldset');
    fieldset.innerHTML = `<legend>${kind.label}</legend>`;
    for (const p of kind.params) {
      const id = `param-${kind.name}-${p.name}`;
      const label = document.createElement('label');
      label.append(p.label);
      const input = document.createElement(p.type === 'json' ? 'textarea' : 'input');
      input.id = id;
      if (p.type === 'bool') { input.type = 'checkbox'; input.checked = p.value; }
      if (p.type === 'int') Object.assign(input, { type: 'number', step: 1, min: p.min, max: p.max, value: p.value });
      if (p.type === 'json') { input.value = p.value; label.style.flexDirection = 'column'; }
      label.append(input);
      fieldset.append(label);
    }
    $('params').append(fieldset);
  }
}

function formValues(kind) {
  return Object.fromEntries(kind.params.map((p) => {
    const input = $(`param-${kind.name}-${p.name}`);
    if (p.type === 'bool') return [p.name, input.checked];
    if (p.type === 'int') {
      const v = Number(input.value);
      if (!Number.isInteger(v) || v < p.min || v > p.max) throw new Error(`${p.name}: an integer from ${p.min} to ${p.max}, not ${input.value}`);
      return [p.name, v];
    }
    try {
      return [p.name, JSON.parse(input.value)];
    } catch (err) {
      throw new Error(`${p.name}: not JSON (${err.message})`);
    }
  }));
}

function setForm(kind, values) {
  for (const p of kind.params) {
    const input = $(`param-${kind.name}-${p.name}`);
    if (values[p.name] === undefined || values[p.name] === null) continue;
    if (p.type === 'bool') input.checked = values[p.name]; else input.value = values[p.name];
  }
}

// -- wiring -----------------------------------------------------------------------------------------

function wire() {
  $('file').addEventListener('change', (e) => e.target.files[0] && guard(() => loadFile(e.target.files[0])));
  const drop = $('drop');
  document.addEventListener('dragover', (e) => { e.preventDefault(); drop.classList.add('over'); });
  document.addEventListener('dragleave', () => drop.classList.remove('over'));
  document.addEventListener('drop', (e) => {
    e.preventDefault();
    drop.classList.remove('over');
    if (e.dataTransfer.files[0]) guard(() => loadFile(e.dataTransfer.files[0]));
  });
  $('open-view').addEventListener('click', () => $('views').value && guard(() => openView($('views').value)));
  $('open-job').addEventListener('click', () => guard(() => openJob($('job-id').value)));
  ['vp-x', 'vp-y', 'vp-z'].forEach((id) => $(id).addEventListener('change', () => {
    if (!state.cloud) return;
    scene.setViewpoint(viewpoint(), centroid(state.cloud.points));
    guard(segment);
  }));
  $('colour-by').addEventListener('change', () => state.cloud && colourCloud());
  $('cancel').addEventListener('click', () => guard(async () => {
    if (!state.job?.id) return;
    state.job.cancelled = true;
    await api.json(`/v1/jobs/${state.job.id}`, { method: 'DELETE' });
  }));
  $('copy-json').addEventListener('click', () => guard(async () => {
    const text = $('selected-json').textContent;
    try {
      await navigator.clipboard.writeText(text);
    } catch { // no clipboard permission (plain http to another host): select it for Ctrl-C
      getSelection().selectAllChildren($('selected-json'));
      document.execCommand('copy');
    }
    showMessage('selected JSON copied', true);
  }));
  scene.renderer.domElement.addEventListener('click', (e) => {
    const i = scene.pick(e);
    if (i !== null) state.results?.select(i);
  });
}

async function start() {
  buildForm();
  wire();
  await guard(async () => {
    state.gripper = (await api.json('/v1/store')).gripper;
    await loadViews();
  });
  const params = new URLSearchParams(location.search);
  if (params.get('job')) await guard(() => openJob(params.get('job'), Number(params.get('item') || 0)));
}

window.viewer = {
  state,
  scene,
  /** Overlay objects of a kind now in the scene ('grasp', 'exemplar', 'attempt', 'com', …). */
  count: (kind) => scene.objects(kind).length,
  select: (i) => state.results?.select(i),
  /** Page coordinates {x, y} where the world point [x, y, z] (m) appears on the canvas. */
  project: (point) => {
    const p = new THREE.Vector3(...point).project(scene.camera);
    const rect = scene.renderer.domElement.getBoundingClientRect();
    return { x: rect.left + ((p.x + 1) / 2) * rect.width, y: rect.top + ((1 - p.y) / 2) * rect.height };
  },
  get busy() { return state.job !== null; },
  ready: start(),
};
