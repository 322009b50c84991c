// The 3-D muscle face in the browser, drawn with WebGL2 exactly as client/face/scene.py draws it
// with moderngl: the same mesh, muscles, texture, camera, lights and shaders (all exported from
// the Python model by `lipsynch face --export-web`).
//
//   import { createFace } from "./face/face.js";
//   const face = await createFace(canvas);            // loads ./face/face.json, face.bin, face.webp
//   face.render({ jaw: 94, ZMJ: 0.8 });              // one frame; keys of lipsynch.common.muscles.PARAMETERS
//   face.resize(640, 480);
//   face.info();                                       // { renderer, vertices, triangles }
//   createFace(canvas, { lodPixels: LOD_PIXELS });     // fewer triangles when drawn small (the call page)

import { Camera } from "./camera.js";
import { splitHead } from "./head.js";
import { coarserTriangles, loadDescription, loadModel } from "./model.js";
import { changedRect, headTurn } from "./redraw.js";
import { colourDepthTarget, deleteTarget } from "./target.js";

const GL_FEATURES = "WebGL2 is not available in this browser (the face needs it: is WebGL or hardware acceleration turned off?)";

function compile(gl, type, source, name) {
  const shader = gl.createShader(type);
  gl.shaderSource(shader, source);
  gl.compileShader(shader);
  if (!gl.getShaderParameter(shader, gl.COMPILE_STATUS)) {
    throw new Error(`the face's ${name} shader does not compile: ${gl.getShaderInfoLog(shader)}`);
  }
  return shader;
}

function program(gl, shaders, name) {
  const p = gl.createProgram();
  gl.attachShader(p, compile(gl, gl.VERTEX_SHADER, shaders[`${name}.vert`], `${name}.vert`));
  gl.attachShader(p, compile(gl, gl.FRAGMENT_SHADER, shaders[`${name}.frag`], `${name}.frag`));
  gl.linkProgram(p);
  if (!gl.getProgramParameter(p, gl.LINK_STATUS)) {
    throw new Error(`the face's ${name} shaders do not link: ${gl.getProgramInfoLog(p)}`);
  }
  return p;
}

async function loadTexture(base, spec) {
  const response = await fetch(new URL(spec.file, base));
  if (!response.ok) throw new Error(`cannot load the face: ${spec.file} answered ${response.status}`);
  const blob = new Blob([await response.arrayBuffer()], { type: "image/webp" });
  // the atlas's values as stored: no colour management, no premultiplication
  return createImageBitmap(blob, { colorSpaceConversion: "none", premultiplyAlpha: "none" });
}

function rendererName(gl) {
  const debug = gl.getExtension("WEBGL_debug_renderer_info");
  const unmasked = debug ? gl.getParameter(debug.UNMASKED_RENDERER_WEBGL) : null;
  return String(unmasked || gl.getParameter(gl.RENDERER));
}

/**
 * On a CPU rasteriser a frame's cost is mostly its triangles, a pixel or two each at 400x300: with
 * `lodPixels` a face drawn small merges vertices that near, and three times that on its flat parts
 * (model.js coarserTriangles), from LOD_FROM.
 */
export const LOD_PIXELS = 1.6;
const LOD_STEP = 0.0025, LOD_FROM = 0.015;
const coarse = new WeakMap(); // triangles -> Map(radius -> coarser mesh)

function poseKey(pose) {
  return JSON.stringify(Object.keys(pose).sort().map((k) => [k, pose[k]]));
}

export async function createFace(canvas, { baseUrl = "./face/", lodPixels = 0 } = {}) {
  const gl = canvas.getContext("webgl2", {
    antialias: false, alpha: false, depth: true, stencil: false, premultipliedAlpha: false,
  });
  if (!gl) throw new Error(GL_FEATURES);
  if (typeof DecompressionStream !== "function") {
    throw new Error("DecompressionStream is not available in this browser: the face's model cannot be unpacked");
  }
  const base = new URL(baseUrl, document.baseURI);
  const description = await loadDescription(base);
  let [model, bitmap] = await Promise.all([loadModel(base, description),
    loadTexture(base, description.texture)]);
  const camera = new Camera(description.camera);
  const keyDir = new Float32Array(description.light.key_dir);
  const draw = description.draw;

  function upload(texture) {
    gl.bindTexture(gl.TEXTURE_2D, texture);
    gl.pixelStorei(gl.UNPACK_FLIP_Y_WEBGL, false);
    gl.pixelStorei(gl.UNPACK_PREMULTIPLY_ALPHA_WEBGL, false);
    gl.pixelStorei(gl.UNPACK_COLORSPACE_CONVERSION_WEBGL, gl.NONE);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGB8, gl.RGB, gl.UNSIGNED_BYTE, bitmap);
    gl.generateMipmap(gl.TEXTURE_2D);
    return texture;
  }

  // Every GL object, built again if the context is lost and restored (a GPU process restart).
  function build() {
    const faceProgram = program(gl, description.shaders, "face");
    const backgroundProgram = program(gl, description.shaders, "background");
    const uniforms = {
      viewProjection: gl.getUniformLocation(faceProgram, "u_view_projection"),
      eye: gl.getUniformLocation(faceProgram, "u_eye"),
      keyDir: gl.getUniformLocation(faceProgram, "u_key_dir"),
      texture: gl.getUniformLocation(faceProgram, "u_texture"),
      head: gl.getUniformLocation(faceProgram, "u_head"),
      headPivot: gl.getUniformLocation(faceProgram, "u_head_pivot"),
      headOn: gl.getUniformLocation(faceProgram, "u_head_on"),
    };
    const vao = gl.createVertexArray();
    gl.bindVertexArray(vao);
    function attribute(name, size, data, usage) {
      const location = gl.getAttribLocation(faceProgram, name);
      const buffer = gl.createBuffer();
      gl.bindBuffer(gl.ARRAY_BUFFER, buffer);
      gl.bufferData(gl.ARRAY_BUFFER, data, usage);
      if (location >= 0) {  // an attribute the shader does not use is optimised away
        gl.enableVertexAttribArray(location);
        gl.vertexAttribPointer(location, size, gl.FLOAT, false, 0, 0);
      }
      return buffer;
    }
    const positionBuffer = attribute("in_position", 3, model.rest, gl.DYNAMIC_DRAW);
    const normalBuffer = attribute("in_normal", 3, model.restNormals, gl.DYNAMIC_DRAW);
    attribute("in_uv", 2, model.uvs, gl.STATIC_DRAW);
    attribute("in_material", 2, model.material, gl.STATIC_DRAW);
    attribute("in_head", 1, model.headWeights, gl.STATIC_DRAW);
    const elements = new Map(); // radius (0: the whole mesh) -> { buffer, ends }
    const full = gl.createBuffer();
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, full);
    gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, indices, gl.STATIC_DRAW);
    elements.set(0, { buffer: full, triangles: indices, ends: [draw.front_closed_triangles, draw.closed_triangles, model.triangleCount] });
    gl.bindVertexArray(null);
    const backgroundVao = gl.createVertexArray();

    const texture = upload(gl.createTexture());
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.LINEAR_MIPMAP_NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.LINEAR);
    return { faceProgram, backgroundProgram, uniforms, vao, positionBuffer, normalBuffer, backgroundVao, texture, elements, frame: null };
  }

  // The triangles to draw `height` buffer pixels high: the whole mesh, or a coarser one (LOD_PIXELS).
  function elementsFor(height) {
    const { elements } = objects;
    const span = 2 * description.camera.distance * Math.tan(description.camera.fov_deg * Math.PI / 360);
    const radius = Math.round(lod * span / height / LOD_STEP) * LOD_STEP;
    if (!(radius >= LOD_FROM)) return elements.get(0);
    if (!elements.has(radius)) {
      if (!coarse.has(model.triangles)) coarse.set(model.triangles, new Map());
      const built = coarse.get(model.triangles);
      if (!built.has(radius)) built.set(radius, coarserTriangles(model.rest, model.restNormals, indices, elements.get(0).ends, radius));
      const { triangles: lodIndices, ends } = built.get(radius);
      const buffer = gl.createBuffer();
      gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, buffer);
      gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, lodIndices, gl.STATIC_DRAW);
      elements.set(radius, { buffer, triangles: lodIndices, ends });
    }
    return elements.get(radius);
  }

  const wide = model.vertexCount > 65535;
  const indices = wide ? Uint32Array.from(model.triangles) : Uint16Array.from(model.triangles);
  const indexType = wide ? gl.UNSIGNED_INT : gl.UNSIGNED_SHORT;
  const indexBytes = wide ? 4 : 2;
  let lod = lodPixels; // 0: always the whole mesh
  let objects = build();
  let lost = false;
  canvas.addEventListener("webglcontextlost", (event) => {
    event.preventDefault();  // ask for the context back
    lost = true;
  });
  canvas.addEventListener("webglcontextrestored", () => {
    objects = build();
    lost = false;
    lastKey = null;
  });

  let lastKey = null;
  const triangles = model.triangleCount;

  // The canvas's frame is drawn into a framebuffer of the face's own and copied to the canvas, so it is
  // kept from one frame to the next (WebGL's own buffer is not): a new pose draws only the rectangle it
  // changes (redraw.js). `shown`: what that frame holds.
  let shown = null; // { elements, front, head, model, positions, normals, touched } (frameOf: a new size)
  const redrawn = { frames: 0, share: 0 }; // frames drawn on the canvas, and the sum of their shares drawn

  function frameOf(width, height) {
    const old = objects.frame;
    if (old && old.width === width && old.height === height) return old;
    if (old) deleteTarget(gl, old);
    objects.frame = colourDepthTarget(gl, width, height);
    shown = null;
    return objects.frame;
  }

  /** The posed mesh into `framebuffer` (null: the canvas), within `viewport`, only `scissor` if given. */
  function drawScene(framebuffer, viewport, scissor, head, front, elements) {
    const { faceProgram, backgroundProgram, uniforms, vao, backgroundVao, texture } = objects;
    const [, , width, height] = viewport;
    gl.bindFramebuffer(gl.FRAMEBUFFER, framebuffer);
    gl.viewport(...viewport);
    if (scissor) {
      gl.enable(gl.SCISSOR_TEST);
      gl.scissor(...scissor);
    }
    gl.clearColor(0, 0, 0, 0);
    gl.clearDepth(1);
    gl.depthMask(true);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.enable(gl.DEPTH_TEST);
    gl.depthFunc(gl.LESS);
    gl.useProgram(faceProgram);
    gl.uniformMatrix4fv(uniforms.viewProjection, false, camera.viewProjection(width / height));
    gl.uniform3fv(uniforms.eye, new Float32Array(camera.eye()));
    gl.uniform3fv(uniforms.keyDir, keyDir);
    gl.uniformMatrix3fv(uniforms.head, true, new Float32Array(head ?? [1, 0, 0, 0, 1, 0, 0, 0, 1]));
    gl.uniform3fv(uniforms.headPivot, new Float32Array(model.headPivot));
    gl.uniform1f(uniforms.headOn, head ? 1 : 0);
    gl.activeTexture(gl.TEXTURE0);
    gl.bindTexture(gl.TEXTURE_2D, texture);
    gl.uniform1i(uniforms.texture, 0);
    gl.bindVertexArray(vao);
    const { buffer, ends: [frontClosed, closed, all] } = elements;
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, buffer);
    // closed parts with back faces culled (from near the front, the backward-facing ones are skipped
    // outright), then the open parts (lids, mouth) from both sides
    gl.enable(gl.CULL_FACE);
    gl.cullFace(gl.BACK);
    gl.frontFace(gl.CCW);
    gl.drawElements(gl.TRIANGLES, 3 * (front ? frontClosed : closed), indexType, 0);
    gl.disable(gl.CULL_FACE);
    gl.drawElements(gl.TRIANGLES, 3 * (all - closed), indexType, 3 * closed * indexBytes);
    // the background last, on the far plane: only the pixels the face left empty are shaded
    gl.depthFunc(gl.LEQUAL);
    gl.depthMask(false);
    gl.useProgram(backgroundProgram);
    gl.bindVertexArray(backgroundVao);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    gl.bindVertexArray(null);
    gl.depthMask(true);
    gl.depthFunc(gl.LESS);
    if (scissor) gl.disable(gl.SCISSOR_TEST);
    if (framebuffer) gl.bindFramebuffer(gl.FRAMEBUFFER, null);
  }

  /**
   * Draw `pose`; with `viewport` ([x, y, width, height] in buffer pixels, from the bottom left) into that
   * rectangle only, the rest of the frame kept; with `framebuffer` (a WebGLFramebuffer with colour and
   * depth) into it rather than the canvas: the page's self-view is drawn so, and copied into a corner.
   * On the canvas only what changed since the frame before is drawn again (`redrawn()` says how much),
   * or with `whole` all of it.
   */
  function render(pose = {}, { viewport = null, framebuffer = null, whole = false } = {}) {
    if (lost) return;  // nothing can be drawn until the context is restored
    const { muscles, head } = splitHead(pose);  // the head turns in the vertex shader (head.js)
    const key = poseKey(muscles);
    if (key !== lastKey) {  // a held pose (silence, a long vowel) is deformed once
      const positions = model.deform(muscles);
      const normals = model.computeNormals(positions);
      gl.bindBuffer(gl.ARRAY_BUFFER, objects.positionBuffer);
      gl.bufferSubData(gl.ARRAY_BUFFER, 0, positions);
      gl.bindBuffer(gl.ARRAY_BUFFER, objects.normalBuffer);
      gl.bufferSubData(gl.ARRAY_BUFFER, 0, normals);
      lastKey = key;
    }
    const front = camera.isFrontal(draw.back_skip_degrees, head);
    if (viewport || framebuffer) {
      const at = viewport ?? [0, 0, gl.drawingBufferWidth, gl.drawingBufferHeight];
      drawScene(framebuffer, at, viewport, head, front, elementsFor(at[3]));
      return;
    }
    const width = gl.drawingBufferWidth, height = gl.drawingBufferHeight;
    const frame = frameOf(width, height);
    const elements = elementsFor(height);
    const headKey = head ? head.join(",") : "";
    let rect = null;
    if (!whole && shown && shown.elements === elements && shown.front === front && shown.head === headKey && shown.model === model) {
      rect = changedRect({
        before: [shown.positions, shown.normals], after: [model.positions, model.normals],
        triangles: elements.triangles, touched: shown.touched, vp: camera.viewProjection(width / height),
        width, height, turn: headTurn(head, model.headPivot, model.headWeights),
      });
    }
    if (rect !== "none") drawScene(frame.framebuffer, [0, 0, width, height], rect, head, front, elements);
    else { // a copy alone does not wake the canvas: WebGL clears a shown frame at its next clear or draw
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      gl.enable(gl.SCISSOR_TEST);
      gl.scissor(0, 0, 1, 1);
      gl.clear(gl.DEPTH_BUFFER_BIT);
      gl.disable(gl.SCISSOR_TEST);
    }
    gl.bindFramebuffer(gl.READ_FRAMEBUFFER, frame.framebuffer);
    gl.bindFramebuffer(gl.DRAW_FRAMEBUFFER, null);
    gl.blitFramebuffer(0, 0, width, height, 0, 0, width, height, gl.COLOR_BUFFER_BIT, gl.NEAREST);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    redrawn.frames++;
    redrawn.share += rect === "none" ? 0 : rect === null ? 1 : rect[2] * rect[3] / (width * height);
    if (!shown || shown.model !== model) {
      const n = model.positions.length;
      shown = { positions: new Float32Array(n), normals: new Float32Array(n), touched: new Uint8Array(n / 3) };
    }
    shown.positions.set(model.positions);
    shown.normals.set(model.normals);
    Object.assign(shown, { elements, front, head: headKey, model });
  }

  /**
   * Draw another head from now on: `next` a FaceModel on the default head's triangles (a peer's fitted
   * face, fitted.js), `image` its atlas (ImageData or an ImageBitmap).
   */
  function useFace(next, image) {
    if (next.triangleCount !== triangles) throw new Error("a face to draw must have the default head's triangles");
    const old = objects;
    // a fitted head shares the default one's uv, material and triangles: only its texture is new
    const same = ["uvs", "material", "headWeights", "triangles"].every((k) => next[k] === model[k]);
    model = next;
    bitmap = image;
    lastKey = null;
    shown = null; // the next frame is drawn whole, with the new head
    if (lost) return;  // built with the new head when the context is restored
    if (same) { upload(old.texture); return; }
    objects = build();
    gl.deleteProgram(old.faceProgram);
    gl.deleteProgram(old.backgroundProgram);
    gl.deleteVertexArray(old.vao);
    gl.deleteVertexArray(old.backgroundVao);
    gl.deleteTexture(old.texture);
    gl.deleteBuffer(old.positionBuffer);
    gl.deleteBuffer(old.normalBuffer);
    for (const { buffer } of old.elements.values()) gl.deleteBuffer(buffer);
    if (old.frame) deleteTarget(gl, old.frame);
  }

  function resize(width, height) {
    const w = Math.round(width);
    const h = Math.round(height);
    if (!(w >= 1 && h >= 1)) throw new Error(`resize(${width}, ${height}): the size must be at least 1x1`);
    canvas.width = w;
    canvas.height = h;
  }

  function info() {
    return { renderer: rendererName(gl), vertices: model.vertexCount, triangles };
  }

  /** Triangles drawn at `height` buffer pixels; `setLod(pixels)` (0: the whole mesh). */
  const drawn = (height) => elementsFor(height).ends[2];
  const setLod = (pixels) => { lod = pixels; };
  /** Build the mesh for `height` now, not in the frame that first draws at that size. */
  const prepare = (height) => { if (!lost) elementsFor(height); };

  // `image`: the atlas drawn now (at the start the default head's, decoded: a fitted face's build reads it)
  /** The canvas frames drawn, and the share of their pixels drawn again, on average. */
  const redrawnShare = () => ({ frames: redrawn.frames, share: redrawn.frames ? redrawn.share / redrawn.frames : null });

  return { render, resize, info, useFace, drawn, setLod, prepare, redrawn: redrawnShare, get model() { return model; }, get image() { return bitmap; } };
}
