// The invite link (`lipsynch token ROOM --party NAME --url URL`) brings the room, the token and the
// name in the page's query. The page reads them once and takes the token out of the address bar, so a
// copied address, a screenshot or a shared screen does not give it away. The token is kept in this
// tab's sessionStorage under its room: a reload of the tab still joins (the token admits for as long as
// it did), while another tab, another window or the address copied elsewhere does not have it, and it
// is gone when the tab closes. Nothing here touches the page: `history` and `storage` are passed in.

export const TOKEN_KEY = "lipsynch.token.";

function stored(storage, room) {
  try { return storage ? storage.getItem(TOKEN_KEY + room) : null; } catch (e) { return null; }
}

/** Keep `token` for `room` in `storage` (sessionStorage); false when the browser refuses to store. */
export function keepToken(storage, room, token) {
  try { storage.setItem(TOKEN_KEY + room, token); return true; } catch (e) { return false; }
}

/** Forget the token kept for `room` (after a refusal that no reload can change). */
export function forgetToken(storage, room) {
  try { storage?.removeItem(TOKEN_KEY + room); } catch (e) { /* storage unavailable: nothing kept */ }
}

/**
 * The page's parameters from its address `href`: those of the query, the token taken from there or,
 * when the query has none, the one kept for its room. Returns {params, address}: `address` is `href`
 * without the token (every other field kept), for `history.replaceState`, or null when `href` holds no
 * token.
 */
export function readInvite(href, storage) {
  const url = new URL(href);
  const params = new URLSearchParams(url.search);
  const room = params.get("room");
  const token = params.get("token");
  if (token === null) {
    const kept = room ? stored(storage, room) : null;
    if (kept) params.set("token", kept);
    return { params, address: null };
  }
  if (room && token) keepToken(storage, room, token);
  url.searchParams.delete("token");
  return { params, address: url.href };
}

/** Read the invite from the page's own address and take the token out of the address bar. */
export function takeInvite(loc = location, hist = history, storage = sessionStorageOrNull()) {
  const { params, address } = readInvite(loc.href, storage);
  if (address !== null) hist.replaceState(hist.state, "", address);
  return params;
}

/** This tab's sessionStorage, or null where the browser blocks it (access then throws). */
export function sessionStorageOrNull() {
  try { return window.sessionStorage; } catch (e) { return null; }
}
