// What the page tells a person when the call cannot start or has ended: the relay's close codes
// (server/close_codes.py) and reasons (server/auth/tokens.py) turned into plain words. Pure: the page
// shows `text` in its alert region and keeps the technical line (reason and code) in its messages.

/** Close codes of the relay (docs/design.md section 4.4). */
export const CLOSE = {
  TRY_AGAIN_LATER: 1013,
  BAD_TOKEN: 4001,
  UNSUPPORTED_VERSION: 4002,
  ROOM_FULL: 4003,
  TOKEN_REVOKED: 4011,
  SERVER_FULL: 4503,
};

const NEW_LINK = "Ask the person who sent you the link for a new one.";

/** Why a 4001 refused the token, from its reason (which names the check that failed), in plain words. */
export function tokenProblem(reason = "") {
  if (/for another room/.test(reason)) return "it is for a different room";
  if (/for another party/.test(reason)) return "it was made out to someone else (check that the name in the link is as it was sent)";
  if (/bad signature/.test(reason)) return "this call server did not make it (it may be for another server, or the server's keys have changed)";
  if (/revoked/.test(reason)) return "it has been withdrawn";
  if (/not yet valid/.test(reason)) return "it is not valid yet (check that this computer's clock is right)";
  if (/old-style/.test(reason)) return "it is of an old kind that this server no longer takes";
  return "it is incomplete or damaged (copy the whole link)";
}

/**
 * The notice for a link that stopped: `phase` is "refused" (closed before the relay welcomed the
 * page), "closed" (closed during the call with a code that trying again cannot help), "unreachable"
 * (never reached, retried and given up) or "lost" (the connection dropped, retried and given up);
 * `code` and `reason` are the last close's. Returns {kind, text}; kind is one of "room_full",
 * "token_expired", "token_refused", "relay_gone", "relay_unreachable", "server_busy", "version", "closed".
 */
export function explain({ phase, code = null, reason = "" } = {}) {
  reason = reason || "";
  if (code === CLOSE.ROOM_FULL) {
    return { kind: "room_full", text: "This call is full: two people are already in it, and a call takes two. Try again once one of them has left, or ask for a link to another room." };
  }
  if (code === CLOSE.BAD_TOKEN && /expired/.test(reason)) {
    return { kind: "token_expired", text: `This invite link has expired. ${NEW_LINK}` };
  }
  if (code === CLOSE.BAD_TOKEN) {
    return { kind: "token_refused", text: `This invite link was not accepted: ${tokenProblem(reason)}. ${NEW_LINK}` };
  }
  if (code === CLOSE.TOKEN_REVOKED) {
    return { kind: "token_refused", text: `Your invite link was withdrawn, so the call has ended. ${NEW_LINK}` };
  }
  if (code === CLOSE.SERVER_FULL || code === CLOSE.TRY_AGAIN_LATER) {
    return { kind: "server_busy", text: "The call server is too busy to take you in right now. Try again in a few minutes." };
  }
  if (code === CLOSE.UNSUPPORTED_VERSION) {
    return { kind: "version", text: "This page and the call server are different versions. Reload the page; if that does not help, tell whoever runs the server." };
  }
  if (phase === "lost") {
    return { kind: "relay_gone", text: "The connection to the call server was lost and has not come back. Check your internet connection, then reload the page to join again." };
  }
  if (phase === "unreachable") {
    return { kind: "relay_unreachable", text: "The call server cannot be reached. Check your internet connection and the link, then reload the page to try again." };
  }
  const why = reason ? ` (${reason})` : "";
  if (phase === "refused") return { kind: "closed", text: `The call server did not let you join${why}. Reload the page to try again.` };
  return { kind: "closed", text: `The call server ended the call${why}. Reload the page to join again.` };
}

/** A refusal after which the token should be forgotten (a reload then asks for a new one). */
export function tokenUseless(kind) {
  return kind === "token_expired" || kind === "token_refused";
}
