// Talking to the service with the user's API key (when the service runs with --api-keys-file).
//
// The key is kept in sessionStorage (this tab only, gone when it closes; never localStorage). It
// goes as `Authorization: Bearer <key>` on fetches and as `?api_key=<key>` on the WebSocket
// upgrade, since browsers cannot set headers on a WebSocket (the service accepts the query form
// on /v1/session only). A 401 or 403 becomes an `AuthError` whose message says what to do.

const STORAGE_KEY = 'facedit.apiKey';

/** A request refused by the service's access control (401 no/bad key, 403 origin not allowed). */
export class AuthError extends Error {
  constructor(status, hadKey, serverMessage = '') {
    super(authMessage(status, hadKey, serverMessage));
    this.status = status;
    this.hadKey = hadKey;
  }
}

/** What to tell the user about a refusal. */
export function authMessage(status, hadKey, serverMessage = '') {
  if (status === 403) {
    return `The service refuses requests from this page's origin (403${serverMessage ? `: ${serverMessage}` : ''}): it must be listed in the service's --cors-origins.`;
  }
  return hadKey
    ? 'The service refused the API key (401: not valid). Check it and enter it again in the API key field.'
    : 'The service needs an API key (401): enter it in the API key field at the top.';
}

/** The key of this tab ('' when none). */
export function apiKey() {
  try {
    return globalThis.sessionStorage?.getItem(STORAGE_KEY) ?? '';
  } catch {
    return ''; // storage disabled
  }
}

/** Keeps `key` for this tab (an empty key forgets it). */
export function setApiKey(key) {
  const k = (key ?? '').trim();
  if (k) sessionStorage.setItem(STORAGE_KEY, k);
  else sessionStorage.removeItem(STORAGE_KEY);
}

/** fetch() with the key; throws AuthError on 401 / 403, returns any other answer. */
export async function apiFetch(url, init = {}) {
  const key = apiKey();
  const headers = new Headers(init.headers ?? {});
  if (key) headers.set('Authorization', `Bearer ${key}`);
  const res = await fetch(url, { ...init, headers });
  if (res.status === 401 || res.status === 403) {
    const body = await res.json().catch(() => null);
    throw new AuthError(res.status, !!key, body?.error?.message ?? '');
  }
  return res;
}

/** ws:// or wss:// URL of `path` on this page's host, with the key as `api_key` when there is one. */
export function wsUrl(path, loc = globalThis.location) {
  const url = new URL(path, loc.href);
  url.protocol = url.protocol === 'https:' ? 'wss:' : 'ws:';
  const key = apiKey();
  if (key) url.searchParams.set('api_key', key);
  return url.href;
}
