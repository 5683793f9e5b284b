// Colour scales and the legend: one perceptual map for every value in [0, 1] (scores,
// probabilities, heights), a qualitative palette for labels (segments, categories).
import * as THREE from 'three';

// viridis, sampled at 9 stops (matplotlib's table): monotone in lightness, readable when grey.
const VIRIDIS = ['#440154', '#472d7b', '#3b528b', '#2c728e', '#21918c', '#28ae80', '#5ec962', '#addc30', '#fde725'];
const STOPS = VIRIDIS.map((hex) => new THREE.Color(hex));

// Tableau 10: table first (grey), then the object clusters.
export const PALETTE = ['#7d7d7d', '#4e79a7', '#f28e2b', '#e15759', '#76b7b2', '#59a14f', '#edc948', '#b07aa1',
  '#ff9da7', '#9c755f'];
export const UNLABELLED = '#d9d9d9';

/** The viridis colour of `t` in [0, 1] (clamped), as a THREE.Color. */
export function scale(t, out = new THREE.Color()) {
  const x = Math.min(Math.max(Number.isFinite(t) ? t : 0, 0), 1) * (STOPS.length - 1);
  const i = Math.min(Math.floor(x), STOPS.length - 2);
  return out.copy(STOPS[i]).lerp(STOPS[i + 1], x - i);
}

/** Colour `i` of the qualitative palette (wraps), as a THREE.Color. */
export function labelColour(i) {
  return new THREE.Color(i < 0 ? UNLABELLED : PALETTE[i % PALETTE.length]);
}

/** A continuous legend (HTML): `title`, the scale from `lo` to `hi` (text). */
export function scaleLegend(title, lo, hi) {
  return `<div>${title}</div><div class="bar" style="background:linear-gradient(to right,${VIRIDIS.join(',')})"></div>`
    + `<div class="ends"><span>${lo}</span><span>${hi}</span></div>`;
}

/** A legend (HTML) of named colours [[name, css colour], …] under `title`. */
export function labelLegend(title, entries) {
  return `<div>${title}</div>` + entries.map(([name, colour]) =>
    `<div><span class="swatch" style="background:${colour}"></span>${name}</div>`).join('');
}
