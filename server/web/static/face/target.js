// An off-screen picture for WebGL to draw into and copy from: colour and depth renderbuffers of one size.
// The face keeps its last frame in one (face.js), the self-view its small picture (js/self_view.js).

/** { framebuffer, color, depth, width, height } on `gl`, of `width` x `height` pixels. */
export function colourDepthTarget(gl, width, height) {
  const storage = (format) => {
    const r = gl.createRenderbuffer();
    gl.bindRenderbuffer(gl.RENDERBUFFER, r);
    gl.renderbufferStorage(gl.RENDERBUFFER, format, width, height);
    return r;
  };
  const color = storage(gl.RGBA8), depth = storage(gl.DEPTH_COMPONENT24);
  const framebuffer = gl.createFramebuffer();
  gl.bindFramebuffer(gl.FRAMEBUFFER, framebuffer);
  gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.RENDERBUFFER, color);
  gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.DEPTH_ATTACHMENT, gl.RENDERBUFFER, depth);
  gl.bindFramebuffer(gl.FRAMEBUFFER, null);
  return { framebuffer, color, depth, width, height };
}

/** Free what colourDepthTarget made. */
export function deleteTarget(gl, { framebuffer, color, depth }) {
  gl.deleteFramebuffer(framebuffer);
  gl.deleteRenderbuffer(color);
  gl.deleteRenderbuffer(depth);
}
