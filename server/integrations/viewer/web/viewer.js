// The browser view of qdslam: reads the WebSocket at /ws (the protocol is in
// server/integrations/viewer/viewer_protocol.hpp) and draws the dense cloud, the sparse map, the
// keyframes and the live camera with three.js (Debian's libjs-three, served by the same server).
import * as THREE from '/three/build/three.module.js';
import {OrbitControls} from '/three/examples/jsm/controls/OrbitControls.js';

const $ = (id) => document.getElementById(id);

// What the page has seen, for whoever inspects it (the headless-browser test reads it).
const view = {
  connected: false,
  messages: 0,
  hello: null,
  state: '',
  exploration_finished: false,
  dense_points_drawn: 0,
  dense_points_total: 0,
  sparse_points_drawn: 0,
  keyframes: 0,
  frames: 0,
  features: 0,
  // Milliseconds from the WebSocket's opening to the newest dense cloud being in the scene, and
  // to the first frame drawn with it.
  dense_ms: null,
  dense_drawn_ms: null,
  poses: 0,
};
window.qdslamView = view;

// --- scene -------------------------------------------------------------------------------------
const container = $('scene');
const renderer = new THREE.WebGLRenderer({antialias: false, preserveDrawingBuffer: true});
renderer.setPixelRatio(window.devicePixelRatio || 1);
renderer.setClearColor(0x101418);
container.appendChild(renderer.domElement);
const scene = new THREE.Scene();
const camera = new THREE.PerspectiveCamera(50, 1, 0.001, 1e6);
camera.position.set(0, 0, 5);
const controls = new OrbitControls(camera, renderer.domElement);
controls.enableDamping = false;
let userMoved = false;
// Drawn only when something changed (a message, the mouse, the window): a browser on the server's
// own machine, with software WebGL, would otherwise take a core from tracking and densification.
let dirty = true;
const redraw = () => {
  dirty = true;
};
controls.addEventListener('start', () => {
  userMoved = true;
});

// The map frame is the first camera's: x right, y down, z forward. Turned by 180 degrees about x,
// it shows up the right way (y up) and a default camera looks along the laparoscope's axis.
const root = new THREE.Group();
root.rotation.x = Math.PI;
scene.add(root);

function pointsMaterial(size, color) {
  return color === undefined ?
      new THREE.PointsMaterial({size, sizeAttenuation: false, vertexColors: THREE.VertexColors}) :
      new THREE.PointsMaterial({size, sizeAttenuation: false, color});
}
const dense = new THREE.Points(new THREE.BufferGeometry(), pointsMaterial(2));
const sparse = new THREE.Points(new THREE.BufferGeometry(), pointsMaterial(2, 0xff7043));
const keyframeLines =
    new THREE.LineSegments(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({color: 0x4fc3f7}));
const pathLine = new THREE.Line(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({color: 0x81d4fa}));
const liveCamera = new THREE.LineSegments(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({color: 0xffeb3b}));
for (const o of [dense, sparse, keyframeLines, pathLine, liveCamera]) {
  o.frustumCulled = false;
  root.add(o);
}
let frustumScale = 0.05;

function resize() {
  const w = container.clientWidth, h = container.clientHeight;
  renderer.setSize(w, h);
  camera.aspect = w / Math.max(1, h);
  camera.updateProjectionMatrix();
}
window.addEventListener('resize', resize);
resize();

const pointCount = (o) => {
  const p = o.geometry.getAttribute('position');
  return p ? p.count : 0;
};

// Frames the dense cloud (or the sparse map while there is none); false when both are empty (the
// server sends an empty dense cloud after a reset).
function fitView() {
  const target = pointCount(dense) > 0 ? dense : sparse;
  if (pointCount(target) === 0) return false;
  target.geometry.computeBoundingSphere();
  root.updateMatrixWorld(true);  // before the first render it is not set yet
  const sphere = target.geometry.boundingSphere.clone().applyMatrix4(root.matrixWorld);
  const r = Math.max(sphere.radius, 1e-6);
  controls.target.copy(sphere.center);
  camera.position.copy(sphere.center).add(new THREE.Vector3(0, 0, 2.2 * r));
  camera.near = r / 1000;
  camera.far = r * 100;
  camera.updateProjectionMatrix();
  controls.update();
  return true;
}
$('fit').addEventListener('click', () => {
  userMoved = false;
  fitView();
});
$('point_size').addEventListener('input', (e) => {
  dense.material.size = Number(e.target.value);
});
for (const [box, obj] of [
         ['show_dense', [dense]], ['show_sparse', [sparse]], ['show_keyframes', [keyframeLines, pathLine]]]) {
  $(box).addEventListener('change', (e) => {
    for (const o of obj) o.visible = e.target.checked;
  });
}

// A camera frustum's 8 line segments in camera coordinates (apex at the origin, looking along +z).
function frustumSegments(s) {
  const w = s * 0.6, h = s * 0.45, d = s;
  const c = [[-w, -h, d], [w, -h, d], [w, h, d], [-w, h, d]];
  const out = [];
  for (let i = 0; i < 4; ++i) {
    out.push([0, 0, 0], c[i]);
    out.push(c[i], c[(i + 1) % 4]);
  }
  return out;
}

function setPositions(geometry, array) {
  geometry.setAttribute('position', new THREE.BufferAttribute(array, 3));
  geometry.computeBoundingSphere();
}

function showPath(poses) {
  view.keyframes = poses.length;
  const centres = new Float32Array(poses.length * 3);
  poses.forEach((p, i) => centres.set([p[0], p[1], p[2]], 3 * i));
  if (poses.length > 1) {
    let sum = 0;
    for (let i = 1; i < poses.length; ++i)
      sum += Math.hypot(poses[i][0] - poses[i - 1][0], poses[i][1] - poses[i - 1][1], poses[i][2] - poses[i - 1][2]);
    frustumScale = Math.max(1e-6, 1.5 * sum / (poses.length - 1));
  }
  const seg = frustumSegments(frustumScale);
  const lines = new Float32Array(poses.length * seg.length * 3);
  const q = new THREE.Quaternion(), v = new THREE.Vector3();
  poses.forEach((p, i) => {
    q.set(p[3], p[4], p[5], p[6]);
    seg.forEach((s, k) => {
      v.set(s[0], s[1], s[2]).applyQuaternion(q);
      lines.set([v.x + p[0], v.y + p[1], v.z + p[2]], 3 * (i * seg.length + k));
    });
  });
  setPositions(pathLine.geometry, centres);
  setPositions(keyframeLines.geometry, lines);
}

function showPose(T) {
  ++view.poses;
  const m = new THREE.Matrix4();
  m.set(...T);
  const seg = frustumSegments(frustumScale * 2);
  const lines = new Float32Array(seg.length * 3);
  const v = new THREE.Vector3();
  seg.forEach((s, k) => {
    v.set(s[0], s[1], s[2]).applyMatrix4(m);
    lines.set([v.x, v.y, v.z], 3 * k);
  });
  setPositions(liveCamera.geometry, lines);
  if ($('follow').checked) {
    const c = new THREE.Vector3().setFromMatrixPosition(m).applyMatrix4(root.matrixWorld);
    const ahead = new THREE.Vector3(0, 0, frustumScale * 10).applyMatrix4(m).applyMatrix4(root.matrixWorld);
    camera.position.copy(c);
    controls.target.copy(ahead);
    controls.update();
  }
}

// --- binary messages ---------------------------------------------------------------------------
function readHeader(buf) {
  const d = new DataView(buf);
  return {
    kind: d.getUint32(0, true),
    count: d.getUint32(4, true),
    stamp: d.getFloat64(8, true),
    a: d.getUint32(16, true),
    b: d.getUint32(20, true)
  };
}

function showCloud(target, buf, h) {
  const xyz = new Float32Array(buf, 24, h.count * 3);
  const rgb = new Uint8Array(buf, 24 + h.count * 12, h.count * 3);
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.BufferAttribute(xyz, 3));
  if (target === dense) g.setAttribute('color', new THREE.BufferAttribute(rgb, 3, true));
  g.computeBoundingSphere();
  target.geometry.dispose();
  target.geometry = g;
}

let frameUrl = null;
function showFrame(buf, h) {
  ++view.frames;
  view.features = h.count;
  const uv = new Float32Array(buf, 24, h.count * 2);
  const jpeg = new Blob([new Uint8Array(buf, 24 + h.count * 8)], {type: 'image/jpeg'});
  if (frameUrl) URL.revokeObjectURL(frameUrl);
  frameUrl = URL.createObjectURL(jpeg);
  const img = $('frame');
  img.onload = () => {
    const c = $('features');
    c.width = h.a;
    c.height = h.b;
    const ctx = c.getContext('2d');
    ctx.clearRect(0, 0, c.width, c.height);
    ctx.strokeStyle = '#69f0ae';
    for (let i = 0; i < h.count; ++i) {
      ctx.beginPath();
      ctx.arc(uv[2 * i], uv[2 * i + 1], 2.5, 0, 2 * Math.PI);
      ctx.stroke();
    }
  };
  img.src = frameUrl;
  $('frame_info').textContent = `${h.a}×${h.b}, ${h.count} tracked features, t = ${h.stamp.toFixed(2)} s`;
}

let fitted = false, openedAt = 0, denseToDraw = false;
function onBinary(buf) {
  const h = readHeader(buf);
  if (h.kind === 1) {
    showCloud(dense, buf, h);
    view.dense_ms = performance.now() - openedAt;
    denseToDraw = true;
    view.dense_points_drawn = h.count;
    view.dense_points_total = h.a;
    $('dense_drawn').textContent = h.count < h.a ? `(${h.count.toLocaleString()} drawn)` : '';
  } else if (h.kind === 2) {
    showCloud(sparse, buf, h);
    view.sparse_points_drawn = h.count;
  } else if (h.kind === 3) {
    showFrame(buf, h);
    return;
  }
  // Framed automatically until the user moves the camera: on every sparse map until the first
  // dense cloud, then on every dense cloud.
  if (!userMoved && (!fitted || h.kind === 1) && fitView()) fitted = fitted || (h.kind === 1 && h.count > 0);
}

// --- text messages -----------------------------------------------------------------------------
function fmt(x, digits = 1) {
  return (typeof x === 'number' && isFinite(x)) ? x.toFixed(digits) : '—';
}

function showStatus(s) {
  view.state = s.tracking_state;
  view.exploration_finished = s.exploration_finished;
  const st = $('state');
  st.textContent = s.tracking_state || '—';
  st.className = 'state ' + (s.tracking_state || '');
  $('fps').textContent = s.fps ? `${fmt(s.fps)} fps` : '';
  $('reason').textContent = s.tracking_reason + (s.exploration_finished ? ' — exploration finished' : '');
  $('source').textContent =
      s.source_state ? `source: ${s.source_state}${s.source_message ? ' — ' + s.source_message : ''}` : '';
  // The atlas: which map the view is in, and what became of the others.
  $('maps').textContent = s.maps ? `${s.map_id} (${s.maps} started, ${s.maps_merged} merged, ` +
          `${s.maps_in_atlas} kept, ${s.loops_closed} loops closed)` :
                                   '—';
  $('keyframes').textContent = s.keyframes.toLocaleString();
  $('sparse_points').textContent = s.sparse_points.toLocaleString();
  $('dense_points').textContent = s.dense_points.toLocaleString();
  $('dense_quality').textContent = s.dense_agreement >= 0 ?
      `${fmt(100 * s.dense_agreement)} % agree within 1 %, median ${fmt(100 * s.dense_median_relative, 2)} %, ` +
          `${fmt(100 * s.dense_coverage)} % of the view covered` :
      '—';
  const body = $('stages').tBodies[0];
  // CPU shares of the whole process's time (the row "process"), where a stage reports its CPU.
  const process = s.stages.find((r) => r.name === 'process');
  const share = (r) =>
      (process && process.cpu_s > 0 && r.cpu_s > 0) ? `${fmt(100 * r.cpu_s / process.cpu_s, 0)} %` : '';
  body.replaceChildren(...s.stages.map((r) => {
    const tr = document.createElement('tr');
    for (const v
             of [r.name, fmt(r.latency_p50_ms, 2), fmt(r.latency_p99_ms, 2),
                 r.queue_capacity ? `${r.queue_depth}/${r.queue_capacity}` : r.queue_depth, r.processed, r.dropped,
                 share(r)]) {
      const td = document.createElement('td');
      td.textContent = v;
      tr.appendChild(td);
    }
    return tr;
  }));
}

let socket = null, nextId = 1;
function showCommands(commands) {
  const box = $('commands');
  box.replaceChildren();
  $('commands_box').style.display = commands.length ? '' : 'none';
  for (const c of commands) {
    const row = document.createElement('div');
    row.className = 'cmd';
    const b = document.createElement('button');
    b.textContent = c.name;
    b.title = c.doc;
    b.dataset.command = c.name;
    row.appendChild(b);
    let input = null;
    if (c.argument) {
      input = document.createElement('input');
      input.placeholder = c.argument;
      row.appendChild(input);
    }
    b.addEventListener('click', () => {
      if (!socket || socket.readyState !== WebSocket.OPEN) return;
      socket.send(JSON.stringify({type: 'command', id: nextId++, command: c.name, argument: input ? input.value : ''}));
    });
    box.appendChild(row);
  }
}

function showReply(r) {
  const li = document.createElement('li');
  li.textContent = `#${r.id}: ${r.message}`;
  if (!r.ok) li.className = 'error';
  $('replies').appendChild(li);
  li.scrollIntoView({block: 'nearest'});
}

function onText(text) {
  const m = JSON.parse(text);
  if (m.type === 'hello') {
    view.hello = m;
    $('title').textContent = m.title;
    document.title = m.title;
    showCommands(m.commands);
    $('frame_box').style.display = m.mode === 'offline' ? 'none' : '';
  } else if (m.type === 'status') {
    showStatus(m);
  } else if (m.type === 'pose') {
    showPose(m.T);
  } else if (m.type === 'path') {
    showPath(m.poses);
  } else if (m.type === 'reply') {
    showReply(m);
  }
}

function connect() {
  socket = new WebSocket(`ws://${location.host}/ws`);
  socket.binaryType = 'arraybuffer';
  socket.onopen = () => {
    openedAt = performance.now();
    view.connected = true;
    $('connection').textContent = 'connected';
    $('connection').className = 'good';
  };
  socket.onmessage = (e) => {
    ++view.messages;
    dirty = true;
    if (typeof e.data === 'string')
      onText(e.data);
    else
      onBinary(e.data);
  };
  socket.onclose = () => {
    view.connected = false;
    $('connection').textContent = 'disconnected, retrying…';
    $('connection').className = 'bad';
    setTimeout(connect, 1000);
  };
}
connect();

controls.addEventListener('change', redraw);
window.addEventListener('resize', redraw);
for (const id of ['show_dense', 'show_sparse', 'show_keyframes', 'point_size', 'fit']) {
  $(id).addEventListener(id === 'fit' ? 'click' : 'input', redraw);
  $(id).addEventListener('change', redraw);
}

function animate() {
  requestAnimationFrame(animate);
  if (!dirty) return;
  dirty = false;
  renderer.render(scene, camera);
  if (denseToDraw) {
    denseToDraw = false;
    view.dense_drawn_ms = performance.now() - openedAt;
  }
}
animate();
