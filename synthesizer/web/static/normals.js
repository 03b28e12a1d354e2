// Vertex normals of the deformed face, as the synthesizer's NormalEstimator computes them
// (synthesizer/renderer.py): each triangle's cross product (its normal times twice its area) summed
// at its corners, then normalised. three.js's computeVertexNormals gives the same numbers, but
// through a Vector3 per corner read: three times slower, and it runs on every drawn frame.

/** Area-weighted normals of the indexed triangles `index` over positions `p` (x, y, z, ...) into `out`. */
export function vertexNormals(index, p, out) {
  out.fill(0);
  for (let t = 0; t < index.length; t += 3) {
    const a = 3 * index[t];
    const b = 3 * index[t + 1];
    const c = 3 * index[t + 2];
    const abx = p[a] - p[b], aby = p[a + 1] - p[b + 1], abz = p[a + 2] - p[b + 2];
    const cbx = p[c] - p[b], cby = p[c + 1] - p[b + 1], cbz = p[c + 2] - p[b + 2];
    const nx = cby * abz - cbz * aby, ny = cbz * abx - cbx * abz, nz = cbx * aby - cby * abx;
    out[a] += nx; out[a + 1] += ny; out[a + 2] += nz;
    out[b] += nx; out[b + 1] += ny; out[b + 2] += nz;
    out[c] += nx; out[c + 1] += ny; out[c + 2] += nz;
  }
  for (let v = 0; v < out.length; v += 3) {
    const length = Math.hypot(out[v], out[v + 1], out[v + 2]) || 1; // a vertex of no triangle keeps 0
    out[v] /= length;
    out[v + 1] /= length;
    out[v + 2] /= length;
  }
}
