// What a kind renderer draws with: the overlay of the scene, the list beside it (click → select,
// JSON copyable), the legend, and a small bar chart. One Results per answer shown.
import * as THREE from 'three';
import { PLYLoader } from 'three/addons/PLYLoader.js';
import { graspObject } from './gripper.js';
import { labelColour, scale, scaleLegend } from './colours.js';

const DIMMED = 0.2; // opacity of the grasps not selected
const meshCache = new Map(); // url → Promise<BufferGeometry>: exemplars repeat across grasps

export class Results {
  /**
   * @param {Scene} scene   the three.js scene (its overlay is cleared here)
   * @param {object} ui     {list, title, chart, selected, selectedJson, setLegend(html)}
   * @param {object} gripper the store's gripper parameters (GET /v1/store `gripper`)
   * @param {Api} api
   */
  constructor(scene, ui, gripper, api) {
    Object.assign(this, { scene, ui, gripper, api });
    this.items = [];
    this.selectedIndex = null;
    this.onSelect = null;
    this.categories = new Map();
    this.pending = [];
    scene.owner = this; // what arrives late for an answer no longer shown is dropped (see later)
    scene.clearOverlay();
    scene.setCloudOpacity(1);
    ui.list.replaceChildren();
    ui.chart.replaceChildren();
    ui.selected.hidden = true;
    ui.setLegend('');
  }

  add(object, kind, index = null) {
    return this.scene.add(object, kind, index);
  }

  removeKind(kind) {
    for (const o of this.scene.objects(kind)) this.scene.overlay.remove(o);
    this.scene.render();
  }

  legend(title, lo, hi) {
    this.ui.setLegend(scaleLegend(title, lo, hi));
  }

  dimCloud() {
    this.scene.setCloudOpacity(0.25);
  }

  categoryColour(category) {
    if (!this.categories.has(category)) this.categories.set(category, labelColour(this.categories.size + 1));
    return this.categories.get(category);
  }

  /**
   * Grasps drawn as hands coloured by score (the answer's range), listed best first; `labelOf`
   * gives a string or a DOM node. Returns each grasp's css colour.
   */
  graspList(title, grasps, labelOf) {
    if (!this.gripper) throw new Error('no gripper to draw with: GET /v1/store failed when the page loaded (reload it)');
    const scores = grasps.map((g) => g.score);
    const lo = Math.min(...scores), hi = Math.max(...scores);
    const t = (s) => (hi > lo ? (s - lo) / (hi - lo) : 1);
    grasps.forEach((g, i) => this.add(graspObject(g, this.gripper, scale(t(g.score))), 'grasp', i));
    if (grasps.length) this.legend('grasp score p(success)', lo.toFixed(3), hi.toFixed(3));
    const colours = grasps.map((g) => `#${scale(t(g.score)).getHexString()}`);
    this.list(title, grasps.map((g, i) => ({ label: labelOf(g, i), colour: colours[i], json: g })));
    return colours;
  }

  /**
   * A point set: `points` [[x,y,z], …] or Float32Array (3n); `colour` a css colour or values in
   * [0, 1] per point (mapped by the scale).
   */
  points(points, colour, kind, index = null, enlarged = false) {
    const flat = points instanceof Float32Array ? points : new Float32Array(points.flat());
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute('position', new THREE.BufferAttribute(flat, 3));
    const material = new THREE.PointsMaterial({ size: enlarged ? 5 : 2, sizeAttenuation: false });
    if (typeof colour === 'string') {
      material.color = new THREE.Color(colour);
    } else {
      const colours = new Float32Array(flat.length);
      const c = new THREE.Color();
      colour.forEach((v, i) => scale(v, c).toArray(colours, 3 * i));
      geometry.setAttribute('color', new THREE.BufferAttribute(colours, 3));
      material.vertexColors = true;
    }
    return this.add(new THREE.Points(geometry, material), kind, index);
  }

  /**
   * Draw with `draw(value)` once `promise` resolves, if this answer is still the one shown; a
   * failure is noted in the list in words. Tracked in `pending` (the browser test waits on it).
   */
  later(promise, draw) {
    const done = promise.then((value) => {
      if (this.scene.owner !== this) return;
      draw(value);
      this.scene.render();
    }).catch((err) => { if (this.scene.owner === this) this.note(err.message); });
    this.pending.push(done);
    return done;
  }

  /**
   * A store mesh (PLY, object frame) placed by `transform` (a THREE.Matrix4, or 4×4 row-major
   * nested arrays), translucent. With an `index`, drawn only while that list item is selected;
   * with `index` null, drawn for the whole answer.
   */
  mesh(url, transform, colour, opacity, kind, index = null) {
    if (!meshCache.has(url)) {
      const loading = this.api.request(url).then((r) => r.arrayBuffer()).then((data) => {
        const geometry = new PLYLoader().parse(data);
        geometry.computeVertexNormals();
        return geometry;
      });
      loading.catch(() => meshCache.delete(url)); // a failed download is retried next time
      meshCache.set(url, loading);
    }
    const matrix = transform.isMatrix4 ? transform : new THREE.Matrix4().set(...transform.flat());
    return this.later(meshCache.get(url), (geometry) => {
      if (index !== null && this.selectedIndex !== index) return; // another item was selected meanwhile
      const mesh = new THREE.Mesh(geometry, new THREE.MeshStandardMaterial({
        color: colour, transparent: true, opacity, depthWrite: false, side: THREE.DoubleSide }));
      mesh.applyMatrix4(matrix);
      this.add(mesh, kind, index);
    });
  }

  /** A line of words under the list (why an answer is empty, what failed to load). */
  note(text) {
    const li = document.createElement('li');
    li.className = 'note';
    li.textContent = text;
    this.ui.list.append(li);
  }

  /** Horizontal bars of [[name, share], …] (shares in [0, 1]). */
  chart(title, entries) {
    const rows = entries.map(([name, share]) => {
      const row = document.createElement('div');
      row.className = 'bar-row';
      row.innerHTML = `<span class="name" title="${name}">${name}</span>`
        + `<span class="bar" style="width:${Math.round(150 * share)}px;background:#${this.categoryColour(name).getHexString()}"></span>`
        + `<span>${(100 * share).toFixed(0)} %</span>`;
      return row;
    });
    const heading = document.createElement('h2');
    heading.textContent = title;
    this.ui.chart.replaceChildren(heading, ...rows);
  }

  /** The list beside the scene: items {label, colour, json}; a click selects. */
  list(title, items) {
    this.items = items;
    this.ui.title.textContent = `${title} (${items.length})`;
    this.ui.list.replaceChildren(...items.map((item, i) => {
      const li = document.createElement('li');
      li.dataset.index = i;
      li.innerHTML = `<span class="dot" style="background:${item.colour}"></span>`;
      li.append(item.label);
      li.addEventListener('click', () => this.select(i));
      return li;
    }));
  }

  /** Highlight item `i` in the list and the scene, show its JSON, run the kind's onSelect. */
  select(i) {
    if (i === null || i < 0 || i >= this.items.length) return;
    this.selectedIndex = i;
    this.ui.list.querySelectorAll('li').forEach((li) => li.classList.toggle('selected', Number(li.dataset.index) === i));
    this.ui.list.children[i].scrollIntoView({ block: 'nearest' });
    for (const o of this.scene.objects('grasp')) {
      o.traverse((part) => {
        if (!part.material) return;
        part.material.userData.opacity ??= part.material.opacity;
        Object.assign(part.material, { transparent: true,
          opacity: part.material.userData.opacity * (o.userData.index === i ? 1 : DIMMED) });
      });
    }
    this.ui.selected.hidden = false;
    this.ui.selectedJson.textContent = JSON.stringify(this.items[i].json, null, 1);
    this.onSelect?.(i);
    this.scene.render();
  }
}
