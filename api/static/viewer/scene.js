// The one three.js scene: the cloud, the table grid, the viewpoint, and an overlay group that
// each kind renderer fills (cleared between answers). z is up, as in the table frame.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/OrbitControls.js';

const POINT_SIZE = 2; // pixels
const GRID_AXES = '#6b717c';
const GRID_LINES = '#434852';

export class Scene {
  constructor(container) {
    this.container = container;
    this.renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(window.devicePixelRatio);
    this.renderer.setClearColor('#2b2f36'); // dark, as RViz: light wireframes and colour maps stand out
    container.prepend(this.renderer.domElement);
    this.scene = new THREE.Scene();
    this.camera = new THREE.PerspectiveCamera(45, 1, 0.005, 50);
    this.camera.up.set(0, 0, 1);
    this.camera.position.set(0.6, -0.6, 0.5);
    this.controls = new OrbitControls(this.camera, this.renderer.domElement);
    this.controls.addEventListener('change', () => this.render());
    this.scene.add(new THREE.AmbientLight('#ffffff', 1.6), this.sun());
    this.grid = new THREE.GridHelper(1, 20, GRID_AXES, GRID_LINES);
    this.viewpoint = new THREE.Group();
    this.cloud = new THREE.Points(new THREE.BufferGeometry(),
      new THREE.PointsMaterial({ size: POINT_SIZE, sizeAttenuation: false, vertexColors: true }));
    this.overlay = new THREE.Group();
    this.scene.add(this.grid, this.viewpoint, this.cloud, this.overlay);
    new ResizeObserver(() => this.resize()).observe(container);
    this.resize();
  }

  sun() {
    const light = new THREE.DirectionalLight('#ffffff', 1.2);
    light.position.set(1, -1, 2);
    return light;
  }

  resize() {
    const { clientWidth: w, clientHeight: h } = this.container;
    if (!w || !h) return;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.render();
  }

  render() {
    this.renderer.render(this.scene, this.camera);
  }

  /** Replace the cloud: `points` Float32Array (3n), `colours` Float32Array (3n, linear RGB). */
  setCloud(points, colours) {
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute('position', new THREE.BufferAttribute(points, 3));
    geometry.setAttribute('color', new THREE.BufferAttribute(colours, 3));
    geometry.computeBoundingSphere();
    this.cloud.geometry.dispose();
    this.cloud.geometry = geometry;
    this.render();
  }

  setCloudColours(colours) {
    this.cloud.geometry.setAttribute('color', new THREE.BufferAttribute(colours, 3));
    this.render();
  }

  setCloudOpacity(opacity) {
    Object.assign(this.cloud.material, { transparent: opacity < 1, opacity, needsUpdate: true });
    this.render();
  }

  /**
   * Aim the camera at the sphere (`centre`, `radius`; default: the cloud's bounding sphere) from
   * near the sensor at `eye`, turned 30° about z: a partial view is only surface from its own side.
   */
  frame(eye, centre, radius) {
    const sphere = this.cloud.geometry.boundingSphere;
    if (!sphere) return;
    const c = centre ? new THREE.Vector3(...centre) : sphere.center.clone();
    const r = radius ?? sphere.radius;
    const from = eye ? new THREE.Vector3(...eye).sub(c) : new THREE.Vector3(1, -1, 0.8);
    from.applyAxisAngle(new THREE.Vector3(0, 0, 1), Math.PI / 6).normalize().multiplyScalar(Math.max(r * 8, 0.45));
    this.camera.position.copy(c).add(from);
    this.controls.target.copy(c);
    this.controls.update();
    this.render();
  }

  /** Lay the grid on the table plane `normal · p + offset = 0`, centred under `centre`, `size` m wide. */
  setTable(normal, offset, centre, size) {
    const n = new THREE.Vector3(...normal).normalize();
    const c = new THREE.Vector3(...centre);
    c.addScaledVector(n, -(n.dot(c) + offset)); // project the centre onto the plane
    const cells = 20;
    this.scene.remove(this.grid);
    this.grid.dispose();
    this.grid = new THREE.GridHelper(size, cells, GRID_AXES, GRID_LINES);
    this.grid.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), n); // GridHelper lies in x-z
    this.grid.position.copy(c);
    this.scene.add(this.grid);
    this.render();
  }

  /** The sensor at `eye` looking at `target`: a small sphere and its line of sight. */
  setViewpoint(eye, target) {
    this.viewpoint.clear();
    if (!eye) return this.render();
    const at = new THREE.Vector3(...eye);
    const marker = new THREE.Mesh(new THREE.SphereGeometry(0.008), new THREE.MeshBasicMaterial({ color: '#ff5a4e' }));
    marker.position.copy(at);
    const sight = new THREE.Line(new THREE.BufferGeometry().setFromPoints([at, new THREE.Vector3(...target)]),
      new THREE.LineDashedMaterial({ color: '#ff5a4e', dashSize: 0.01, gapSize: 0.01 }));
    sight.computeLineDistances();
    this.viewpoint.add(marker, sight);
    this.render();
  }

  clearOverlay() {
    this.overlay.traverse((o) => { o.geometry?.dispose(); });
    this.overlay.clear();
    this.render();
  }

  /** Add `object` to the overlay, tagged `kind` (what `count` counts) and, if given, list index `index`. */
  add(object, kind, index) {
    object.userData = { ...object.userData, kind, index };
    this.overlay.add(object);
    return object;
  }

  /** Overlay objects tagged `kind` (e.g. 'grasp', 'exemplar'). */
  objects(kind) {
    return this.overlay.children.filter((o) => o.userData.kind === kind);
  }

  /** The list index of the overlay object under a click, or null. */
  pick(event) {
    const rect = this.renderer.domElement.getBoundingClientRect();
    const ndc = new THREE.Vector2(((event.clientX - rect.left) / rect.width) * 2 - 1,
      -((event.clientY - rect.top) / rect.height) * 2 + 1);
    const ray = new THREE.Raycaster();
    ray.params.Line.threshold = 0.004;
    ray.params.Points.threshold = 0.004;
    ray.setFromCamera(ndc, this.camera);
    for (const hit of ray.intersectObjects(this.overlay.children, true)) {
      for (let o = hit.object; o; o = o.parent) {
        if (Number.isInteger(o.userData.index)) return o.userData.index;
      }
    }
    return null;
  }
}
