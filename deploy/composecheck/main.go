// composecheck loads compose files the way `docker compose config` does (compose-go: the compose-spec
// schema, interpolation, merging of anchors and overrides) and fails on the first problem. No Docker
// engine is needed, so CI validates docker/compose*.yaml with it where compose cannot run.
//
//	go run ./deploy/composecheck docker/compose.cluster.yaml
package main

import (
	"context"
	"fmt"
	"os"
	"path/filepath"

	"github.com/compose-spec/compose-go/v2/cli"
)

func main() {
	if len(os.Args) < 2 {
		fmt.Fprintln(os.Stderr, "usage: composecheck FILE.yaml [PROFILE...]")
		os.Exit(2)
	}
	file := os.Args[1]
	opts, err := cli.NewProjectOptions([]string{file},
		cli.WithWorkingDirectory(filepath.Dir(file)),
		cli.WithOsEnv,
		cli.WithProfiles(os.Args[2:]),
		cli.WithResolvedPaths(true),
	)
	if err != nil {
		fmt.Fprintln(os.Stderr, "composecheck:", err)
		os.Exit(1)
	}
	project, err := opts.LoadProject(context.Background())
	if err != nil {
		fmt.Fprintln(os.Stderr, "composecheck:", file, err)
		os.Exit(1)
	}
	for _, name := range project.ServiceNames() {
		fmt.Printf("composecheck: %s: service %s ok\n", file, name)
	}
}
