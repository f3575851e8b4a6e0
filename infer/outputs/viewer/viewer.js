// seamgpt viewer: the mesh with a checker texture or per-face distortion, its seams, and the UV
// layout, one seam source at a time. Everything it shows is embedded in the page (no server,
// no network). three.js is the unmodified npm release's minified build embedded as text: the three
// modules are linked here by pointing their import specifiers at blob URLs of each other.
const html = document.documentElement;
const fail = (msg) => {
  html.dataset.error = String(msg);
  document.getElementById('error').textContent = 'viewer error: ' + msg;
};
window.addEventListener('error', (e) => fail(e.message));
window.addEventListener('unhandledrejection', (e) => fail(e.reason && e.reason.message || e.reason));

const text = (id) => document.getElementById(id).textContent;
const blobURL = (src) => URL.createObjectURL(new Blob([src], { type: 'text/javascript' }));
const coreURL = blobURL(text('three-core'));
const moduleURL = blobURL(text('three-module').replaceAll('from"./three.core.min.js"', `from"${coreURL}"`));
const orbitURL = blobURL(text('three-orbit').replaceAll("from 'three'", `from '${moduleURL}'`));
const THREE = await import(moduleURL);
const { OrbitControls } = await import(orbitURL);

const DATA = JSON.parse(text('seamgpt-data'));
const b64 = (s, T) => {
  const bin = atob(s);
  const bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  return new T(bytes.buffer);
};
const P = b64(DATA.positions, Float32Array); // (V*3)
const FACES = b64(DATA.faces, Uint32Array); // (F*3)
const F = FACES.length / 3;
const params = new URLSearchParams(location.hash.slice(1));

// ---- colours ----------------------------------------------------------------------------
// Every colour here is sRGB, as in the PNG previews (infer.outputs.preview's palette, given in DATA); the
// 3D mesh's vertex colours are converted to three.js's linear working space where they are set
// (toLinear), so that the screen shows the PNGs' colours: as raw numbers they were taken as
// linear and drawn lighter, the dark red of the ramp's top as a raspberry close to the fold's magenta.
const STRETCH_MAX = DATA.stretch_max; // the colour bar saturates here
const STOPS = DATA.palette.stretch_stops; // white -> yellow -> orange -> red -> dark red
function stretchRGB(e) {
  if (!Number.isFinite(e)) return [0.6, 0.6, 0.6];
  const t = Math.min(Math.max(e / STRETCH_MAX, 0), 1);
  const x = t * (STOPS.length - 1), i = Math.min(Math.floor(x), STOPS.length - 2), f = x - i;
  return STOPS[i].map((a, k) => a + (STOPS[i + 1][k] - a) * f);
}
const srgbOut = {};
function chartRGB(c) { // golden-ratio hues: neighbours in id order far apart
  const h = (c * 0.618034) % 1;
  new THREE.Color().setHSL(h, 0.55, 0.72).getRGB(srgbOut, THREE.SRGBColorSpace);
  return [srgbOut.r, srgbOut.g, srgbOut.b];
}
const FLIP_RGB = DATA.palette.fold;
const linear = new THREE.Color();
function toLinear(rgb) { // sRGB [0, 1] -> the renderer's linear working space
  linear.setRGB(rgb[0], rgb[1], rgb[2], THREE.SRGBColorSpace);
  return [linear.r, linear.g, linear.b];
}

// ---- variants: one per seam source ---------------------------------------------------------
const variants = DATA.variants.map((v) => {
  const uvq = b64(v.uv, Uint16Array); // (F*3*2) corner UVs quantised over the variant's UV box
  const uv = new Float32Array(uvq.length);
  const [u0, v0, u1, v1] = v.uv_box;
  for (let i = 0; i < uvq.length; i += 2) {
    uv[i] = u0 + (uvq[i] / 65535) * (u1 - u0);
    uv[i + 1] = v0 + (uvq[i + 1] / 65535) * (v1 - v0);
  }
  return { ...v, uvN: uvq, uv, chart: b64(v.chart, Uint32Array), stretch: b64(v.stretch, Float32Array),
           folded: b64(v.folded, Uint8Array), seamPairs: b64(v.seams, Uint32Array) };
});
for (const v of variants) {
  // faces of each chart (CSR), for highlighting
  const count = new Uint32Array(v.n_charts + 1);
  for (let f = 0; f < F; f++) count[v.chart[f] + 1]++;
  for (let c = 0; c < v.n_charts; c++) count[c + 1] += count[c];
  const fill = count.slice(0, v.n_charts), list = new Uint32Array(F);
  for (let f = 0; f < F; f++) list[fill[v.chart[f]]++] = f;
  v.chartStart = count; v.chartFaces = list;
}

// ---- the 3D scene -------------------------------------------------------------------------
const box = new THREE.Box3().setFromArray(P);
const centre = box.getCenter(new THREE.Vector3());
const diag = box.getSize(new THREE.Vector3()).length() || 1;
const pos = new Float32Array(F * 9);
for (let f = 0; f < F; f++) for (let c = 0; c < 3; c++) {
  const v = FACES[3 * f + c];
  for (let k = 0; k < 3; k++) pos[9 * f + 3 * c + k] = P[3 * v + k] - centre.getComponent(k);
}
// smooth normals: area-weighted face normals summed per welded vertex, then per corner
const vn = new Float32Array(P.length);
const a = new THREE.Vector3(), b = new THREE.Vector3(), cc = new THREE.Vector3(), n = new THREE.Vector3();
for (let f = 0; f < F; f++) {
  a.fromArray(pos, 9 * f); b.fromArray(pos, 9 * f + 3); cc.fromArray(pos, 9 * f + 6);
  n.subVectors(b, a).cross(cc.sub(a));
  for (let c = 0; c < 3; c++) { const v = FACES[3 * f + c]; vn[3 * v] += n.x; vn[3 * v + 1] += n.y; vn[3 * v + 2] += n.z; }
}
const nrm = new Float32Array(F * 9);
for (let f = 0; f < F; f++) for (let c = 0; c < 3; c++) {
  const v = FACES[3 * f + c];
  n.set(vn[3 * v], vn[3 * v + 1], vn[3 * v + 2]).normalize();
  nrm.set([n.x, n.y, n.z], 9 * f + 3 * c);
}
const geom = new THREE.BufferGeometry();
geom.setAttribute('position', new THREE.BufferAttribute(pos, 3));
geom.setAttribute('normal', new THREE.BufferAttribute(nrm, 3));
geom.setAttribute('uv', new THREE.BufferAttribute(new Float32Array(F * 6), 2));
geom.setAttribute('color', new THREE.BufferAttribute(new Float32Array(F * 9), 3));

function checkerTexture() {
  const N = 8, S = 32, cv = document.createElement('canvas');
  cv.width = cv.height = N * S;
  const g = cv.getContext('2d');
  for (let i = 0; i < N; i++) for (let j = 0; j < N; j++) {
    g.fillStyle = (i + j) % 2 ? '#2b2b2b' : '#f0f0f0';
    g.fillRect(i * S, j * S, S, S);
  }
  g.fillStyle = '#d23c28'; // one marked square per tile shows orientation and mirroring
  g.fillRect(S / 4, S / 4, S / 2, S / 8);
  g.fillRect(S / 4, S / 4, S / 8, S / 2);
  const t = new THREE.CanvasTexture(cv);
  t.wrapS = t.wrapT = THREE.RepeatWrapping;
  t.colorSpace = THREE.SRGBColorSpace;
  t.anisotropy = 4;
  return t;
}
const checker = checkerTexture();
const material = new THREE.MeshLambertMaterial({ side: THREE.DoubleSide, polygonOffset: true, polygonOffsetFactor: 1, polygonOffsetUnits: 1 });
const mesh = new THREE.Mesh(geom, material);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xe9edf2);
scene.add(mesh);
scene.add(new THREE.HemisphereLight(0xffffff, 0x666677, 1.6));
const sun = new THREE.DirectionalLight(0xffffff, 1.6);
sun.position.set(0.4, 0.8, 1.0);
const seamGeom = new THREE.BufferGeometry();
const seamColour = new THREE.Color().setRGB(...DATA.palette.seam, THREE.SRGBColorSpace); // the PNGs' seam blue
const seamLines = new THREE.LineSegments(seamGeom, new THREE.LineBasicMaterial({ color: seamColour }));
scene.add(seamLines);
const hiGeom = new THREE.BufferGeometry();
const hiMesh = new THREE.Mesh(hiGeom, new THREE.MeshBasicMaterial({ color: 0x1e90ff, transparent: true, opacity: 0.55,
  side: THREE.DoubleSide, depthWrite: false, polygonOffset: true, polygonOffsetFactor: -1, polygonOffsetUnits: -1 }));
scene.add(hiMesh);

const host = document.getElementById('view3d');
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio || 1);
host.appendChild(renderer.domElement);
const camera = new THREE.PerspectiveCamera(35, 1, diag * 0.01, diag * 20);
// on the mesh's broadest side (infer.outputs.viewer.view_direction: +z, glTF's front, unless the side or
// the top shows clearly more), at the distance that frames the bounding box
const VIEW_DISTANCE = Math.hypot(0.25, 1.55);
camera.position.set(...DATA.view.map((x) => x * diag * VIEW_DISTANCE));
camera.add(sun);
scene.add(camera);
const controls = new OrbitControls(camera, renderer.domElement);
controls.addEventListener('change', () => render());

function render() { renderer.render(scene, camera); }
function resize() {
  const w = host.clientWidth, h = host.clientHeight;
  renderer.setSize(w, h);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
  const side = document.getElementById('uvwrap');
  const s = Math.max(100, Math.min(side.clientWidth, side.clientHeight) - 4);
  uvCanvas.style.width = uvCanvas.style.height = s + 'px';
  render();
}

// ---- UV layout panel ------------------------------------------------------------------------
const uvCanvas = document.getElementById('uv');
const ug = uvCanvas.getContext('2d');
const UVS = uvCanvas.width;
let uvImage = null; // the layout without highlight, redrawn only when the source or mode changes
const GRID = 128; // a uniform grid over the unit square: faces per cell, for exact hover picking

function buildGrid(v) {
  if (v.grid) return;
  const cells = new Array(GRID * GRID);
  for (let f = 0; f < F; f++) {
    let x0 = 1, y0 = 1, x1 = 0, y1 = 0;
    for (let c = 0; c < 3; c++) {
      const x = v.uvN[6 * f + 2 * c] / 65535, y = v.uvN[6 * f + 2 * c + 1] / 65535;
      x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y);
    }
    const i0 = Math.floor(x0 * (GRID - 1e-6)), i1 = Math.floor(x1 * (GRID - 1e-6));
    const j0 = Math.floor(y0 * (GRID - 1e-6)), j1 = Math.floor(y1 * (GRID - 1e-6));
    for (let i = i0; i <= i1; i++) for (let j = j0; j <= j1; j++) (cells[j * GRID + i] ||= []).push(f);
  }
  v.grid = cells;
}
function pickUV(v, x, y) { // (x, y) in [0, 1]^2 of the layout's box: the face under it, or -1
  buildGrid(v);
  const cell = v.grid[Math.floor(y * (GRID - 1e-6)) * GRID + Math.floor(x * (GRID - 1e-6))] || [];
  for (const f of cell) {
    const q = (c) => [v.uvN[6 * f + 2 * c] / 65535, v.uvN[6 * f + 2 * c + 1] / 65535];
    const [p0, p1, p2] = [q(0), q(1), q(2)];
    const d = (p1[0] - p0[0]) * (p2[1] - p0[1]) - (p2[0] - p0[0]) * (p1[1] - p0[1]);
    if (d === 0) continue;
    const s = ((p1[0] - x) * (p2[1] - y) - (p2[0] - x) * (p1[1] - y)) / d;
    const t = ((p2[0] - x) * (p0[1] - y) - (p0[0] - x) * (p2[1] - y)) / d;
    if (s >= 0 && t >= 0 && s + t <= 1) return f;
  }
  return -1;
}
function faceRGB(v, f) {
  if (mode === 'stretch') return v.folded[f] ? FLIP_RGB : stretchRGB(v.stretch[f]);
  if (mode === 'plain') return [0.8, 0.8, 0.8];
  return v.folded[f] ? FLIP_RGB : chartRGB(v.chart[f]);
}
const css = (rgb) => `rgb(${rgb.map((x) => Math.round(255 * x)).join(',')})`;
function tri(f, v) {
  ug.beginPath();
  for (let c = 0; c < 3; c++) {
    const x = (v.uvN[6 * f + 2 * c] / 65535) * (UVS - 1), y = (1 - v.uvN[6 * f + 2 * c + 1] / 65535) * (UVS - 1);
    c ? ug.lineTo(x, y) : ug.moveTo(x, y);
  }
  ug.closePath();
}
function drawUV() {
  const v = variants[current];
  ug.fillStyle = '#fff';
  ug.fillRect(0, 0, UVS, UVS);
  const outline = F <= 20000;
  ug.lineWidth = 0.5;
  ug.strokeStyle = 'rgba(0,0,0,0.25)';
  for (let f = 0; f < F; f++) {
    tri(f, v);
    ug.fillStyle = css(faceRGB(v, f));
    ug.fill();
    if (outline) ug.stroke();
    else { ug.strokeStyle = ug.fillStyle; ug.stroke(); ug.strokeStyle = 'rgba(0,0,0,0.25)'; } // closes hairline gaps
  }
  uvImage = ug.getImageData(0, 0, UVS, UVS);
}
function drawHighlight(chartId) {
  const v = variants[current];
  ug.putImageData(uvImage, 0, 0);
  if (chartId < 0) return;
  ug.fillStyle = 'rgba(30,144,255,0.75)';
  ug.strokeStyle = 'rgb(20,80,200)';
  for (let k = v.chartStart[chartId]; k < v.chartStart[chartId + 1]; k++) {
    tri(v.chartFaces[k], v); ug.fill(); ug.stroke();
  }
}

// ---- state ------------------------------------------------------------------------------------
const MODES = ['checker', 'stretch', 'charts', 'plain'];
let mode = MODES.includes(params.get('mode')) ? params.get('mode') : 'checker';
let current = Math.min(Math.max(parseInt(params.get('source') || '0', 10) || 0, 0), variants.length - 1);
let selected = -1;

function select(chartId) {
  selected = chartId;
  const v = variants[current];
  const pick = document.getElementById('pick');
  if (chartId < 0) {
    hiGeom.setAttribute('position', new THREE.BufferAttribute(new Float32Array(0), 3));
    pick.textContent = 'hover a chart in the UV layout, or click the mesh';
  } else {
    const s = v.chartStart[chartId], e = v.chartStart[chartId + 1];
    const hp = new Float32Array((e - s) * 9);
    let sum = 0, m = 0;
    for (let k = s; k < e; k++) {
      const f = v.chartFaces[k];
      hp.set(pos.subarray(9 * f, 9 * f + 9), 9 * (k - s));
      if (Number.isFinite(v.stretch[f])) { sum += v.stretch[f]; m++; }
    }
    hiGeom.setAttribute('position', new THREE.BufferAttribute(hp, 3));
    pick.textContent = `chart ${chartId} of ${v.n_charts}: ${e - s} faces, mean distortion ${(m ? sum / m : NaN).toFixed(3)}`;
  }
  html.dataset.selected = String(chartId);
  drawHighlight(chartId);
  render();
}

function applyVariant() {
  const v = variants[current];
  geom.attributes.uv.array.set(v.uv);
  geom.attributes.uv.needsUpdate = true;
  const col = geom.attributes.color.array;
  for (let f = 0; f < F; f++) {
    const rgb = toLinear(faceRGB(v, f));
    for (let c = 0; c < 3; c++) col.set(rgb, 9 * f + 3 * c);
  }
  geom.attributes.color.needsUpdate = true;
  material.map = mode === 'checker' ? checker : null;
  material.vertexColors = mode !== 'checker';
  material.needsUpdate = true;
  // checker squares of about the same 3D size in every source: UVs carry the area-normalising scale
  checker.repeat.set(v.checker_repeat, v.checker_repeat);
  const sp = new Float32Array(v.seamPairs.length * 3);
  for (let i = 0; i < v.seamPairs.length; i++) {
    for (let k = 0; k < 3; k++) sp[3 * i + k] = P[3 * v.seamPairs[i] + k] - centre.getComponent(k);
  }
  seamGeom.setAttribute('position', new THREE.BufferAttribute(sp, 3));
  seamGeom.computeBoundingSphere();
  seamLines.visible = document.getElementById('show-seams').checked;
  const d = v.distortion;
  document.getElementById('figures').innerHTML =
    `<span>mean distortion <b>${d.mean.toFixed(4)}</b> &middot; worst chart ${d.worst_chart.toFixed(3)}` +
    ` &middot; angular ${d.angular.toFixed(3)} &middot; area ${d.area.toFixed(3)} &middot; median ${d.median.toFixed(3)} &middot; p95 ${d.p95.toFixed(3)}` +
    ` &middot; flipped ${(100 * d.flipped_frac).toFixed(2)}% (folded ${(100 * d.folded_frac).toFixed(2)}%) &middot; <b>${v.n_charts}</b> charts` +
    ` &middot; ${v.seamPairs.length / 2} seam edges &middot; packing ${(100 * d.packing).toFixed(1)}%</span>` +
    (d.mean > DATA.texturable ? ` <span style="color:#b00">&#9888; over ${DATA.texturable}: not an atlas to texture with</span>` : '');
  document.getElementById('label3d').textContent = `${v.name}: ${mode}`;
  document.getElementById('labeluv').textContent = `UV layout (${v.name})`;
  document.getElementById('legend-note').textContent = v.note || '';
  for (const [i, el] of document.querySelectorAll('#sources button').entries()) el.classList.toggle('on', i === current);
  for (const el of document.querySelectorAll('#modes button')) el.classList.toggle('on', el.dataset.mode === mode);
  drawUV();
  select(-1);
}

// ---- controls ---------------------------------------------------------------------------------
variants.forEach((v, i) => {
  const el = document.createElement('button');
  el.textContent = v.name;
  el.title = v.note || v.name;
  el.onclick = () => { current = i; applyVariant(); };
  document.getElementById('sources').appendChild(el);
});
MODES.forEach((m) => {
  const el = document.createElement('button');
  el.textContent = m;
  el.dataset.mode = m;
  el.onclick = () => { mode = m; applyVariant(); };
  document.getElementById('modes').appendChild(el);
});
document.getElementById('show-seams').onchange = (e) => { seamLines.visible = e.target.checked; render(); };

uvCanvas.addEventListener('mousemove', (e) => {
  const r = uvCanvas.getBoundingClientRect();
  const f = pickUV(variants[current], (e.clientX - r.left) / r.width, 1 - (e.clientY - r.top) / r.height);
  const c = f >= 0 ? variants[current].chart[f] : -1;
  if (c !== selected) select(c);
});
let down = null;
renderer.domElement.addEventListener('pointerdown', (e) => { down = [e.clientX, e.clientY]; });
renderer.domElement.addEventListener('pointerup', (e) => {
  if (!down || Math.hypot(e.clientX - down[0], e.clientY - down[1]) > 4) return; // a drag orbits
  const r = renderer.domElement.getBoundingClientRect();
  const ndc = new THREE.Vector2(((e.clientX - r.left) / r.width) * 2 - 1, -((e.clientY - r.top) / r.height) * 2 + 1);
  const ray = new THREE.Raycaster();
  ray.setFromCamera(ndc, camera);
  const hit = ray.intersectObject(mesh)[0];
  select(hit ? variants[current].chart[hit.faceIndex] : -1);
});
window.addEventListener('resize', resize);

// legend colour bar
const bar = document.getElementById('bar-canvas'), bg = bar.getContext('2d');
for (let x = 0; x < bar.width; x++) { bg.fillStyle = css(stretchRGB((x / (bar.width - 1)) * STRETCH_MAX)); bg.fillRect(x, 0, 1, bar.height); }
document.getElementById('bar-range').textContent = `0 (isometric) ... ${STRETCH_MAX}+ \u00b7 magenta: folded \u00b7 blue lines: seams`;

// for scripted checks (the headless browser test): page coordinates of what a user would point at
window.seamgptViewer = {
  faces: F,
  cameraDirection() { // unit vector from the mesh's centre (the orbit target) to the camera
    return camera.position.clone().sub(controls.target).normalize().toArray();
  },
  shownRGB(f) { // face f's colour as the 3D view is given it, back in sRGB (before lighting)
    const c = new THREE.Color().fromArray(geom.attributes.color.array, 9 * f), out = {};
    c.getRGB(out, THREE.SRGBColorSpace);
    return [out.r, out.g, out.b];
  },
  seamRGB() { const out = {}; seamLines.material.color.getRGB(out, THREE.SRGBColorSpace); return [out.r, out.g, out.b]; },
  chartOf: (f) => variants[current].chart[f],
  uvPoint(f) { // the centre of face f in the UV layout
    const v = variants[current], r = uvCanvas.getBoundingClientRect();
    let x = 0, y = 0;
    for (let c = 0; c < 3; c++) { x += v.uvN[6 * f + 2 * c] / 65535 / 3; y += v.uvN[6 * f + 2 * c + 1] / 65535 / 3; }
    return { x: r.left + x * r.width, y: r.top + (1 - y) * r.height };
  },
  nearestFace() { // the front-facing face nearest the camera, and its centre on the screen
    let best = -1, bd = Infinity;
    const c = new THREE.Vector3(), nn = new THREE.Vector3(), to = new THREE.Vector3();
    for (let f = 0; f < F; f++) {
      c.set(0, 0, 0);
      for (let k = 0; k < 3; k++) c.add(new THREE.Vector3().fromArray(pos, 9 * f + 3 * k));
      c.divideScalar(3);
      a.fromArray(pos, 9 * f); b.fromArray(pos, 9 * f + 3); cc.fromArray(pos, 9 * f + 6);
      nn.subVectors(b, a).cross(cc.sub(a));
      to.subVectors(camera.position, c);
      const d = to.length();
      if (Math.abs(nn.dot(to)) > 0.3 * nn.length() * d && d < bd) { bd = d; best = f; }
    }
    c.set(0, 0, 0);
    for (let k = 0; k < 3; k++) c.add(new THREE.Vector3().fromArray(pos, 9 * best + 3 * k));
    c.divideScalar(3).project(camera);
    const r = renderer.domElement.getBoundingClientRect();
    return { face: best, x: r.left + (c.x + 1) / 2 * r.width, y: r.top + (1 - c.y) / 2 * r.height };
  },
};

applyVariant();
resize();
requestAnimationFrame(() => {
  render();
  html.dataset.faces = String(F);
  html.dataset.variants = String(variants.length);
  html.dataset.mode = mode;
  html.dataset.ready = '1'; // the scene has been drawn once: what a headless test waits for
});
