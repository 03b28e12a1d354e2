// The viewer page: watches one live session (the newest, or the one picked from the list), rebuilds
// its face from the wire bytes (avatar.js) and draws it with WebGL (three.js), Blinn-Phong shaded as
// the synthesizer's own renderer shades it (shading.js).
// window.ninebyte = {session, frames, fps, bytes, ...} is for tests and monitoring.

import * as THREE from 'three';
import { loadAvatar } from './avatar.js';
import { FrameDecoder, WireError, parseHeader } from './wire.js';
import { openTransport } from './transport.js';
import { faceMaterial, BACKGROUND } from './shading.js';

const state = {
  session: null, frames: 0, fps: 0, bytes: 0, drawn: 0, dropped: 0, ready: false, error: null, showMs: 0,
  last: null, fapValues: null, sessions: [], header: null, // the watched session's parsed header, once in
};
window.ninebyte = state;

const $ = (id) => document.getElementById(id);
const TEXT_EVERY_MS = 250;
const status = (text) => { $('status').textContent = text; };

/** Multisampling unless the GL is software (a headless browser, no GPU): there it doubles a frame's
 *  cost. ?antialias=1 or =0 overrides. */
function wantAntialias() {
  const asked = new URLSearchParams(location.search).get('antialias');
  if (asked !== null) return asked !== '0';
  const gl = document.createElement('canvas').getContext('webgl2');
  const info = gl?.getExtension('WEBGL_debug_renderer_info');
  const renderer = gl ? String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER)) : '';
  gl?.getExtension('WEBGL_lose_context')?.loseContext();
  return !/swiftshader|llvmpipe|software/i.test(renderer);
}

function setupScene(avatar, canvas) {
  const renderer = new THREE.WebGLRenderer({ canvas, antialias: wantAntialias() });
  renderer.outputColorSpace = THREE.LinearSRGBColorSpace; // colours as the synthesizer's renderer writes them
  const scene = new THREE.Scene();
  scene.background = new THREE.Color().setRGB(...BACKGROUND, THREE.LinearSRGBColorSpace);
  const material = faceMaterial();
  avatar.meshes.forEach((mesh) => { mesh.material = material; });
  scene.add(avatar.scene);
  const cam = avatar.description.camera;
  const camera = new THREE.PerspectiveCamera(cam.fov_y_deg, canvas.width / canvas.height, 0.01, 2.0);
  camera.position.set(...cam.eye);
  camera.lookAt(...cam.target);
  return { renderer, scene, camera };
}

/** The six bars: each fill is its own compositor layer (viewer.css), so moving it every frame costs
 *  no paint; the percentages are text (layout, paint, raster) and change a few times a second. */
function setupBars(names) {
  const bars = names.map((name) => {
    const row = document.createElement('div');
    row.className = 'bar';
    row.innerHTML = `<span>${name}</span><span class="track"><span class="fill"></span></span><span class="value">0%</span>`;
    $('bars').append(row);
    return { fill: row.querySelector('.fill'), value: row.querySelector('.value') };
  });
  const shown = { scale: new Array(names.length).fill(-1), percent: new Array(names.length).fill(-1) };
  return (p, withText) => p.forEach((v, i) => {
    if (v !== shown.scale[i]) { // the bytes move in steps of 1/255: most frames change few bars
      shown.scale[i] = v;
      bars[i].fill.style.transform = `scaleX(${v})`;
    }
    const percent = Math.round(100 * v);
    if (withText && percent !== shown.percent[i]) {
      shown.percent[i] = percent;
      bars[i].value.textContent = `${percent}%`;
    }
  });
}

class Session {
  /** The watched session: its header, decoder and the newest frame not yet drawn. */
  constructor(id, header, decoder) {
    Object.assign(this, { id, header, decoder, pending: null, lastIndex: -1 });
  }
}

/** The page's state machine: which session is watched, its frames as they come, the draw loop. */
class Viewer {
  constructor(avatar) {
    this.avatar = avatar;
    this.description = avatar.description;
    this.view = setupScene(avatar, $('face'));
    this.showBars = setupBars(this.description.synthesis.expressions);
    this.session = null;
    this.follow = true;
    this.drawTimes = [];
    this.textShownAt = -Infinity;
    $('follow').addEventListener('change', (e) => { this.follow = e.target.checked; if (this.follow) this.pickNewest(); });
    this.transport = openTransport(`ws://${location.host}/ws`, {
      onStatus: status,
      onSessions: (list) => this.onSessions(list),
      onHeader: (id, bytes) => this.onHeader(id, bytes),
      onFrames: (first, bytes) => this.onFrames(first, bytes),
      onEnded: (id, reason) => this.onEnded(id, reason),
      onError: (message) => { state.error = message; status(message); },
    });
  }

  onSessions(list) {
    state.sessions = list;
    this.renderList(list);
    if (this.follow || !list.some((s) => s.id === state.session)) this.pickNewest();
  }

  onHeader(id, bytes) {
    const d = this.description;
    try {
      const header = parseHeader(bytes, d.header);
      if (header.fingerprint !== d.model_fingerprint) {
        throw new WireError(`the session's model ${header.fingerprint.slice(0, 12)}... is not this avatar's `
          + `${d.model_fingerprint.slice(0, 12)}...: its frames would be rebuilt wrongly`);
      }
      this.session = new Session(id, header, new FrameDecoder(d.frame, d.residual, header.residual));
      Object.assign(state, { frames: 0, dropped: 0, drawn: 0, error: null, header });
      $('caption').textContent = `${header.sessionName ?? id} · ${header.fps} fps`;
    } catch (error) {
      this.session = null;
      state.error = error.message;
      $('caption').textContent = error.message;
    }
  }

  onFrames(first, bytes) {
    const session = this.session;
    if (!session) return;
    const size = session.decoder.size;
    try {
      for (let k = 0; k * size < bytes.length; k++) {
        const index = first + k;
        const frame = session.decoder.decode(bytes, k * size);
        if (session.lastIndex >= 0 && index > session.lastIndex + 1) state.dropped += index - session.lastIndex - 1;
        session.lastIndex = index;
        session.pending = { index, ...frame }; // only the newest is drawn: frames do not depend on each other
        state.frames += 1;
      }
    } catch (error) {
      state.error = `frame ${first}: ${error.message}`;
    }
    state.bytes = this.transport.bytes;
  }

  onEnded(id, reason) {
    if (this.session && this.session.id === id) {
      $('caption').textContent = `${id} ended: ${reason}`;
      this.session = null;
      state.session = null;
    }
  }

  watch(id) {
    if (id === state.session) return;
    Object.assign(state, { session: id, header: null, frames: 0, bytes: 0, dropped: 0, drawn: 0 });
    this.session = null;
    this.transport.watch(id);
    this.renderList(state.sessions);
  }

  pickNewest() {
    const list = state.sessions;
    this.watch(list.length ? list[list.length - 1].id : null);
  }

  renderList(list) {
    $('sessions').replaceChildren(...list.map((s) => {
      const li = document.createElement('li');
      const button = document.createElement('button');
      button.textContent = `${s.name ?? s.id} (${s.fps} fps)`;
      button.dataset.session = s.id;
      if (s.id === state.session) button.className = 'watching';
      button.addEventListener('click', () => { this.follow = false; $('follow').checked = false; this.watch(s.id); });
      li.append(button);
      return li;
    }));
    if (!list.length) $('caption').textContent = 'no live session';
  }

  /** One animation frame: draw the newest frame if there is one the face has not shown yet. */
  draw(now) {
    const frame = this.session?.pending;
    if (frame) {
      this.session.pending = null;
      const t0 = performance.now();
      state.fapValues = this.avatar.show(frame);
      state.showMs = 0.9 * state.showMs + 0.1 * (performance.now() - t0); // rebuild cost, CPU (a running mean)
      state.last = frame;
      this.showBars(frame.probabilities, false); // the bar lengths; their percentages with the text below
      this.view.renderer.render(this.view.scene, this.view.camera);
      state.drawn += 1;
      state.drawnAt = Date.now(); // wall clock of the newest draw: latency against the sender's clock
      this.drawTimes.push(now);
    }
    while (this.drawTimes.length && this.drawTimes[0] < now - 1000) this.drawTimes.shift();
    state.fps = this.drawTimes.length;
    if (now - this.textShownAt > TEXT_EVERY_MS) this.showText(now);
  }

  /** The percentages, pose and rate lines, a few times a second: text is layout, paint and raster
   *  (on a software GL a share of the frame); the bars' lengths move every frame. */
  showText(now) {
    this.textShownAt = now;
    const f = state.last;
    if (f) this.showBars(f.probabilities, true);
    $('pose').textContent = f ? `yaw ${f.yaw.toFixed(1)}°  pitch ${f.pitch.toFixed(1)}°  roll ${f.roll.toFixed(1)}°` : '';
    $('rate').textContent = `${state.frames} frames · ${state.fps} fps drawn · ${state.bytes} bytes`;
  }

  start() {
    this.view.renderer.render(this.view.scene, this.view.camera); // the neutral face until a session comes
    this.view.renderer.setAnimationLoop((now) => this.draw(now));
  }
}

/** For tests and monitoring: the posed vertices of the drawn frame, and a summary of its pixels
 *  ({width, height, face: share of pixels that are not the background, sum: a checksum}). */
function exposeProbes(avatar, view) {
  state.posedVertices = () => {
    const parts = avatar.posedVertices();
    return Object.fromEntries(Object.entries(parts).map(([k, v]) => [k, Array.from(v)]));
  };
  state.readPixels = () => {
    view.renderer.render(view.scene, view.camera);
    const gl = view.renderer.getContext();
    const { drawingBufferWidth: width, drawingBufferHeight: height } = gl;
    const pixels = new Uint8Array(width * height * 4);
    gl.readPixels(0, 0, width, height, gl.RGBA, gl.UNSIGNED_BYTE, pixels);
    const bg = BACKGROUND.map((c) => Math.round(255 * c));
    let face = 0;
    let sum = 0;
    for (let i = 0; i < pixels.length; i += 4) {
      if (Math.abs(pixels[i] - bg[0]) + Math.abs(pixels[i + 1] - bg[1]) + Math.abs(pixels[i + 2] - bg[2]) > 12) face++;
      sum = (sum * 31 + pixels[i] + 7 * pixels[i + 1] + 13 * pixels[i + 2]) % 1000000007;
    }
    return { width, height, face: face / (width * height), sum };
  };
}

async function main() {
  let avatar;
  try {
    avatar = await loadAvatar('/avatar.glb');
  } catch (error) {
    state.error = `cannot load the avatar: ${error.message}`;
    status(state.error);
    return;
  }
  let viewer;
  try {
    viewer = new Viewer(avatar);
  } catch (error) { // three.js throws when the browser gives no WebGL2 context (blocklisted, or no GL at all)
    state.error = `cannot draw: ${error.message}`;
    status(state.error);
    return;
  }
  viewer.start();
  exposeProbes(avatar, viewer.view);
  state.ready = true;
  status('ready');
}

main();
