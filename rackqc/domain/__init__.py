"""The ground floor: what a product, a CMM report, a bench run and a channel are, and the errors
that name a file's mistake. Every other package imports these; they import no other package."""
