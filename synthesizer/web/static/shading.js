// The synthesizer's own shading (synthesizer/renderer.py's shaders, ported to WebGL2), so the page
// looks like the MP4 of the same session: Blinn-Phong (exponent 40) with a warm key light from the
// upper left, a cool fill from the right, a soft rim and "wrapped" diffuse for skin; per-vertex
// colour and specular strength (the glTF's COLOR_0 and _SPECULAR); the inside of the mask darkened.

import * as THREE from 'three';

export const BACKGROUND = [0.20, 0.23, 0.27];

const VERTEX = /* glsl */ `
attribute float _specular;
varying vec3 v_pos;
varying vec3 v_normal;
varying vec4 v_color;
void main() {
  vec4 world = modelMatrix * vec4(position, 1.0);
  v_pos = world.xyz;
  v_normal = mat3(modelMatrix) * normal;  // the nodes only rotate and translate
  v_color = vec4(color, _specular);
  gl_Position = projectionMatrix * viewMatrix * world;
}`;

const FRAGMENT = /* glsl */ `
varying vec3 v_pos;
varying vec3 v_normal;
varying vec4 v_color;
const vec3 KEY = vec3(-0.4319, 0.5279, 0.7198);
const vec3 FILL = vec3(0.7328, 0.0564, 0.6765);
const float WRAP = 0.25;
void main() {
  vec3 n = normalize(v_normal);
  vec3 base = v_color.rgb;
  bool inside = !gl_FrontFacing;
  if (inside) n = -n;
  vec3 v = normalize(cameraPosition - v_pos);
  float key = max((dot(n, KEY) + WRAP) / (1.0 + WRAP), 0.0);
  float fill = max((dot(n, FILL) + WRAP) / (1.0 + WRAP), 0.0);
  float rim = 1.0 - max(dot(n, v), 0.0);
  rim = rim * rim * rim;
  vec3 h = normalize(KEY + v);
  float spec = pow(max(dot(n, h), 0.0), 40.0) * v_color.a * step(0.0, dot(n, KEY));
  vec3 c = base * (0.20 + key * vec3(1.08, 1.03, 0.95) + fill * vec3(0.34, 0.37, 0.45) + 0.25 * rim)
           + spec * vec3(1.0, 0.97, 0.92);
  if (inside) c = 0.35 * base;
  gl_FragColor = vec4(clamp(c, 0.0, 1.0), 1.0);
}`;

export function faceMaterial() {
  return new THREE.ShaderMaterial({
    vertexShader: VERTEX, fragmentShader: FRAGMENT, // three.js's GLSL dialect: it makes them GLSL ES 3.00
    vertexColors: true, side: THREE.DoubleSide,
  });
}
